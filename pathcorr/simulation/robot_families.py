"""Industrial robot families from published OPW dimension figures, as cell-file tables.

Lengths are the manufacturers' dimension drawings as collected for the OPW solver
(Brandstötter, Angerer, Hofbaur 2014; ROS-Industrial ``opw_kinematics``), in mm; offsets
and signs map the controller's joint values to the OPW model angles in pathcorr's
convention ``theta = signs * q - offsets`` (:mod:`pathcorr.kinematics.opw`). Checked:
the flange at q = 0 is where the drawings put it (IRB 2400: x 940, z 1455 mm; M-20iA:
x 1085, z 1565 mm; KR 16: arm horizontal, x 1725, z 710 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Family:
    """One robot family: OPW figures (mm, deg) and a seed pose for inverse kinematics.

    ``seed_deg`` (6,) is an elbow-up pose with the flange pointing down and forward, the
    configuration a cell engineer teaches; joint 1 of it is turned toward the work.
    """

    name: str
    a1_mm: float
    a2_mm: float
    b_mm: float
    c1_mm: float
    c2_mm: float
    c3_mm: float
    c4_mm: float
    offsets_deg: tuple[float, ...]
    signs: tuple[int, ...]
    lower_deg: tuple[float, ...]
    upper_deg: tuple[float, ...]
    seed_deg: tuple[float, ...]

    @property
    def arm_m(self) -> float:
        """Upper arm plus forearm (m): the scale of the reachable workspace."""
        return (self.c2_mm + math.hypot(self.c3_mm, self.a2_mm)) * 1e-3

    def kinematics(self) -> dict:
        """The ``[robots.<name>.kinematics]`` table."""
        return {
            "type": "opw",
            "a1_mm": self.a1_mm,
            "a2_mm": self.a2_mm,
            "b_mm": self.b_mm,
            "c1_mm": self.c1_mm,
            "c2_mm": self.c2_mm,
            "c3_mm": self.c3_mm,
            "c4_mm": self.c4_mm,
            "offsets_deg": list(self.offsets_deg),
            "signs": list(self.signs),
            "lower_deg": list(self.lower_deg),
            "upper_deg": list(self.upper_deg),
        }


_KUKA_SIGNS = (-1, 1, 1, -1, 1, -1)
FAMILIES: dict[str, Family] = {
    "kr16": Family(
        "kr16",
        260.0,
        -35.0,
        0.0,
        675.0,
        680.0,
        670.0,
        115.0,
        (0.0, -90.0, 0.0, 0.0, 0.0, 0.0),
        _KUKA_SIGNS,
        (-185.0, -155.0, -130.0, -350.0, -130.0, -350.0),
        (185.0, 35.0, 154.0, 350.0, 130.0, 350.0),
        (0.0, -90.0, 100.0, 0.0, 80.0, 0.0),
    ),
    "kr210": Family(
        "kr210",
        350.0,
        -41.0,
        0.0,
        675.0,
        1150.0,
        1200.0,
        215.0,
        (0.0, -90.0, 0.0, 0.0, 0.0, 0.0),
        _KUKA_SIGNS,
        (-185.0, -140.0, -120.0, -350.0, -122.5, -350.0),
        (185.0, -5.0, 168.0, 350.0, 122.5, 350.0),
        (0.0, -90.0, 100.0, 0.0, 80.0, 0.0),
    ),
    "irb2400": Family(
        "irb2400",
        100.0,
        -135.0,
        0.0,
        615.0,
        705.0,
        755.0,
        85.0,
        (0.0, 0.0, -90.0, 0.0, 0.0, 0.0),
        (1, 1, 1, 1, 1, 1),
        (-180.0, -100.0, -60.0, -200.0, -120.0, -400.0),
        (180.0, 110.0, 65.0, 200.0, 120.0, 400.0),
        (0.0, 0.0, 10.0, 0.0, 60.0, 0.0),
    ),
    "m20ia": Family(
        "m20ia",
        150.0,
        -250.0,
        0.0,
        525.0,
        790.0,
        835.0,
        100.0,
        (0.0, 0.0, -90.0, 0.0, 0.0, 180.0),
        (1, 1, -1, -1, -1, -1),
        (-170.0, -100.0, -185.0, -200.0, -140.0, -270.0),
        (170.0, 160.0, 273.0, 200.0, 140.0, 270.0),
        (0.0, 0.0, -10.0, 0.0, -60.0, 0.0),
    ),
}
"""Robot families by name: KUKA KR 16-2, KUKA KR 210, ABB IRB 2400, FANUC M-20iA."""
