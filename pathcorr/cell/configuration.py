"""The ``config`` field of a measurement program, series or point: the robot configuration.

Accepted forms (docs/cells.md):

* ``config = { shoulder = "front", elbow = "up", wrist = "noflip" }`` with an optional
  ``turns = [0, 0, 0, 0, 0, 1]`` (one integer per joint);
* ``config = { kuka_status = 2 }`` (KUKA ``Status``; turns free);
* ``config = { abb_confdata = [0, -1, 0, 0] }`` (ABB ``[cf1, cf4, cf6, cfx]``; fixes the
  turns of axes 1, 4 and 6).

See :mod:`pathcorr.kinematics.configuration` for the definitions.
"""

from __future__ import annotations

from pathcorr.cell.schema import Table
from pathcorr.errors import KinematicsError
from pathcorr.kinematics.configuration import ELBOW, SHOULDER, WRIST, Configuration

_FORMS = "{shoulder, elbow, wrist[, turns]}, {kuka_status} or {abb_confdata}"


def read_configuration(t: Table, key: str = "config",
                       default: Configuration | None = None) -> Configuration | None:
    """The configuration at ``t.key`` (``default`` when absent); errors name the field."""
    if not t.has(key):
        t.raw(key, None)
        return default
    c = t.table(key)
    try:
        if c.has("kuka_status"):
            out = Configuration.from_kuka_status(c.integer("kuka_status", minimum=0, maximum=7))
        elif c.has("abb_confdata"):
            cf = c.raw("abb_confdata")
            if not (isinstance(cf, list) and len(cf) == 4 and all(type(v) is int for v in cf)):
                raise c.error("abb_confdata", "4 integers [cf1, cf4, cf6, cfx]", cf)
            out = Configuration.from_abb(*cf)
        elif c.has("shoulder") or c.has("elbow") or c.has("wrist"):
            turns = c.raw("turns", None)
            if turns is not None and not (isinstance(turns, list) and all(type(v) is int for v in turns)):
                raise c.error("turns", "a list of integers, one per joint", turns)
            out = Configuration(c.text("shoulder", choices=list(SHOULDER.values())),
                                c.text("elbow", choices=list(ELBOW.values())),
                                c.text("wrist", choices=list(WRIST.values())),
                                None if turns is None else tuple(turns))
        else:
            raise t.error(key, f"one of the forms {_FORMS}", t.data[key])
    except KinematicsError as exc:
        raise t.error(key, f"a valid configuration ({exc})") from exc
    c.done()
    return out
