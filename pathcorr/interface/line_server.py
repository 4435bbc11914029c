"""The line server: one interface server for the robots of every station of a line.

The transports, timeouts and the background worker are the station server's
(:mod:`pathcorr.interface.server`); every connection and serial line gets a
:class:`~pathcorr.interface.line_session.LineSession` on one
:class:`~pathcorr.interface.line_hub.LineHub`. The measurement run's corrections and every
station's re-found corrections are computed one at a time in the worker thread, so the loop
answers within milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable

from pathcorr.correction.station import Station
from pathcorr.interface.line_hub import LineHub
from pathcorr.interface.line_session import LineSession
from pathcorr.interface.server import InterfaceServer, payload_limit, run_server
from pathcorr.line.model import Line


class LineServer(InterfaceServer):
    """The server of a line: ``station`` is the measurement station (its cell is the line's)."""

    def __init__(self, line: Line, station: Station, recorder=None) -> None:
        super().__init__(station, line.cell.interface)
        limit = payload_limit(line.cell.interface)
        self.line_hub = LineHub(line, station, limit, background=self._background, recorder=recorder)
        self.hub = self.line_hub.measurement

    def new_session(self, peer: str) -> LineSession:
        return LineSession(self.line_hub, peer)


def run_line_server(line: Line, station: Station, host: str, port: int, serial_device: str = "",
                    announce: Callable[[str], None] = print, recorder=None) -> int:
    """Serve the line until SIGINT or SIGTERM (as :func:`pathcorr.interface.server.run_server`);
    ``recorder`` archives the station visits (:class:`pathcorr.archive.line_recorder.LineArchive`)."""
    return run_server(station, line.cell.interface, host, port, serial_device, announce,
                      make_server=lambda: LineServer(line, station, recorder))
