"""Study ``located_wire``: the pre-locating design over the robot interface, against the taught poses.

Run from the repository root (about 15 s per seed and design on one core)::

    python -m studies.located_wire [--cell cells/frame-rail-kr210.toml] [--seeds 1 2 3 4]

Per seed a real TCP server (the simulator as its sensor, :class:`LocatingSensor`) on a
background thread; the measurement robot of ``pathcorr robot-sim`` trains and measures ``WO``
at the taught poses, or ``--located`` (``WO/locate``, LOCATION, ``WO`` shifted); then every
application robot fetches its corrections and scores them against the simulator's truth. It
prints, per seed and design, the row statuses and the applied rows' 3-D error (the
application robots' own errors included) against the truth.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import threading

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.correction.station import Station
from pathcorr.interface.client import Client, TcpLink
from pathcorr.interface.server import InterfaceServer
from pathcorr.simulation.located_sensor import LocatingSensor
from pathcorr.simulation.robot_sim import application_robot, measurement_robot
from pathcorr.stats import rms
from pathcorr.texttables import table


def one_run(cell, seed: int, located: bool) -> list:
    """Every application row (:class:`pathcorr.simulation.robot_sim.AppliedRow`) of one work object."""
    sensor = LocatingSensor(cell, seed)
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    call = lambda coro: asyncio.run_coroutine_threadsafe(coro, loop).result(600)  # noqa: E731
    iface = dataclasses.replace(cell.interface, idle_timeout=120.0)
    server = InterfaceServer(Station(cell, sensor), iface)
    _, port = call(server.start_tcp("127.0.0.1", 0))
    rows = []
    try:
        with Client(TcpLink("127.0.0.1", port)) as c:
            measurement_robot(c, cell, "WO", wait=300.0, located=located)
        for robot in sorted({a.robot for a in cell.applications}):
            with Client(TcpLink("127.0.0.1", port)) as c:
                report = application_robot(c, cell, robot, sensor.truth, "WO")
            rows += [r for p in report.programs for r in p.rows]
    finally:
        call(server.close())
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)
        loop.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default="cells/frame-rail-kr210.toml")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    args = parser.parse_args(argv)
    logging.disable(logging.WARNING)
    cell = load_cell(args.cell)
    out = []
    for seed in args.seeds:
        for located in (False, True):
            rows = one_run(cell, seed, located)
            after = np.array([r.after_mm for r in rows if r.applied])
            counts: dict[str, int] = {}
            for r in rows:
                counts[r.status] = counts.get(r.status, 0) + 1
            out.append([seed, "located" if located else "taught", len(rows),
                        ", ".join(f"{k} {v}" for k, v in sorted(counts.items())), rms(after),
                        float(after.max()) if len(after) else float("nan")])
    print(table(["seed", "measured at", "rows", "statuses", "applied 3-D rms [mm]", "max [mm]"], out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
