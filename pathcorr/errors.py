"""The one exception tree of pathcorr.

Every error the project raises on purpose derives from :class:`PathcorrError`, so a caller
can catch the project's errors without catching programming errors. Third-party errors
(tomllib, pinocchio, zarr, sockets) are wrapped at the edge into one of these, with a
message that names the file, field, packet or archive and what was expected.
"""


class PathcorrError(Exception):
    """Base of every error raised by pathcorr, estimation and planner."""


class CellError(PathcorrError):
    """A cell file is unreadable or invalid; the message names the file and field path."""


class KinematicsError(PathcorrError):
    """A robot model cannot be built, or a pose cannot be reached."""


class SensorError(PathcorrError):
    """A profile or sensor configuration is malformed."""


class FeatureError(SensorError):
    """Bad input to feature extraction (wrong shape, unknown kind, ...)."""


class TrainingError(PathcorrError):
    """A training run cannot produce a usable sensitivity matrix."""


class EstimationError(PathcorrError):
    """The joint estimation cannot be built or solved."""


class PlanningError(PathcorrError):
    """Correction limits or kinematic feasibility cannot be evaluated."""


class ProtocolError(PathcorrError):
    """A packet is malformed or unexpected; carries the protocol error code."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


class StationError(PathcorrError):
    """A station request that is not legal now, or names what the station does not have."""


class UnknownPointError(StationError):
    """The request names a correction point the measurement program does not have."""


class OutOfOrderError(StationError):
    """The request is not legal in the station's current step (training, run, idle)."""


class NoRunError(StationError):
    """No finished measurement run is available yet."""


class OutputError(PathcorrError):
    """An output place (a file, a folder, an archive) cannot be written."""


class ArchiveError(PathcorrError):
    """An archive is unreadable, of an unknown format version, or damaged."""


def unknown_choice(what: str, got: object, valid: "list[str] | tuple[str, ...]") -> str:
    """Return the standard message for a value that is not one of the valid choices."""
    return f"unknown {what} {got!r}; valid choices: {', '.join(sorted(map(str, valid)))}"
