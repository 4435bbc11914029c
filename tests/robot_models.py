"""The project's own robot models for the tests: 6R OPW arms from published dimension figures.

Each entry of :data:`FIGURES` is a robot's OPW geometry (Brandstötter, Angerer, Hofbaur
2014: seven lengths, joint offsets and sign corrections, ``theta = signs * q - offsets``)
and its joint limits, as published:

* ``abb_irb2400`` and ``kuka_kr6_r700_sixx``: the figures listed with the OPW solver
  (Brandstötter et al. 2014; ROS-Industrial ``opw_kinematics``, ``opw_parameters_examples.h``),
  limits from the makers' data sheets;
* ``staubli_tx40``: the same source, a lateral offset ``b`` (its offsets are the source's
  guess; the model is consistent whatever they are);
* ``kuka_kr16_2``: the KR 16-2 data-sheet dimensions (260, 675, 680, 670, 35 and 158 mm),
  written in OPW form (its forearm axis 35 mm *below* the upper arm's, so ``a2 = +0.035``
  where the KR 6's, above, is -0.035); its ``tool0`` at q = 0 is (1.768, 0, 0.640) m as in
  FACTS.md.

:func:`urdf_text` writes a URDF the way ROS-Industrial support packages do: every link
frame parallel to ``base_link`` at q = 0, joint origins the joint positions at q = 0, the
joint axes signed, a fixed ``tool0`` frame (z out of the flange) on the last link. It is
built from the figures by its own chain at q = 0, not by :mod:`pathcorr.kinematics.opw`,
so that the two models of the same figures are independent. The URDFs under
``tests/data/`` are its output; regenerate them with ``python tests/robot_models.py``
(``tests/test_robot_models.py`` checks that they are up to date).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pathcorr.kinematics.opw import OpwParameters

DATA_DIR = Path(__file__).resolve().parent / "data"
"""Where the generated URDFs live (``<name>.urdf``)."""

_DEG = np.pi / 180.0
_KUKA = {"offsets_deg": (0.0, -90.0, 0.0, 0.0, 0.0, 0.0), "signs": (-1, 1, 1, -1, 1, -1)}
_ELBOW_UP = {"offsets_deg": (0.0, 0.0, -90.0, 0.0, 0.0, 0.0), "signs": (1, 1, 1, 1, 1, 1)}

FIGURES: dict[str, dict] = {
    "abb_irb2400": {
        "lengths_m": {"a1": 0.100, "a2": -0.135, "b": 0.0,
                      "c1": 0.615, "c2": 0.705, "c3": 0.755, "c4": 0.085},
        **_ELBOW_UP,
        "lower_deg": (-180.0, -100.0, -60.0, -200.0, -120.0, -400.0),
        "upper_deg": (180.0, 110.0, 65.0, 200.0, 120.0, 400.0),
    },
    "kuka_kr6_r700_sixx": {
        "lengths_m": {"a1": 0.025, "a2": -0.035, "b": 0.0,
                      "c1": 0.400, "c2": 0.315, "c3": 0.365, "c4": 0.080},
        **_KUKA,
        "lower_deg": (-170.0, -190.0, -120.0, -185.0, -120.0, -350.0),
        "upper_deg": (170.0, 45.0, 156.0, 185.0, 120.0, 350.0),
    },
    "kuka_kr16_2": {
        "lengths_m": {"a1": 0.260, "a2": 0.035, "b": 0.0,
                      "c1": 0.675, "c2": 0.680, "c3": 0.670, "c4": 0.158},
        **_KUKA,
        "lower_deg": (-185.0, -155.0, -130.0, -350.0, -130.0, -350.0),
        "upper_deg": (185.0, 35.0, 154.0, 350.0, 130.0, 350.0),
    },
    "staubli_tx40": {
        "lengths_m": {"a1": 0.0, "a2": 0.0, "b": 0.035,
                      "c1": 0.320, "c2": 0.225, "c3": 0.225, "c4": 0.065},
        **_ELBOW_UP,
        "lower_deg": (-180.0, -125.0, -138.0, -270.0, -120.0, -270.0),
        "upper_deg": (180.0, 125.0, 138.0, 270.0, 133.5, 270.0),
    },
}
"""Published figures per robot: lengths in m, offsets and limits in deg (robot joint values)."""

NAMES: tuple[str, ...] = tuple(FIGURES)
"""The robots the tests have their own models of."""

_AXES = ("z", "y", "y", "z", "y", "z")
_UNIT = {"y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def opw_parameters(name: str) -> OpwParameters:
    """:class:`OpwParameters` (SI) of robot ``name`` (one of :data:`NAMES`)."""
    f = FIGURES[name]
    return OpwParameters(**f["lengths_m"], offsets=np.radians(f["offsets_deg"]), signs=np.array(f["signs"]),
                         lower=np.radians(f["lower_deg"]), upper=np.radians(f["upper_deg"]))


def urdf_path(name: str) -> Path:
    """Path of robot ``name``'s generated URDF under ``tests/data/``."""
    return DATA_DIR / f"{name}.urdf"


def _rotation(axis: str, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by ``angle`` rad about the unit ``axis`` ('y' or 'z')."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw (rad) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        return float(np.arctan2(-R[1, 2], R[1, 1])), float(pitch), 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), float(pitch), float(np.arctan2(R[1, 0], R[0, 0]))


def chain_at_zero(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm at robot joint values q = 0, in ``base_link`` axes (m).

    Returns joint positions (6, 3), signed joint axes (6, 3) (the direction about which
    a positive ``q_i`` turns) and the ``tool0`` pose (4, 4), from the OPW figures: model
    angles ``theta = -offsets``, link vectors ``(a1, b, c1)``, ``(0, 0, c2)``, ``(a2, 0, c3)``
    and the flange ``c4`` along the last z axis.
    """
    f = FIGURES[name]
    L = f["lengths_m"]
    theta = -np.radians(f["offsets_deg"])
    links = (np.zeros(3), np.array([L["a1"], L["b"], L["c1"]]), np.array([0.0, 0.0, L["c2"]]),
             np.array([L["a2"], 0.0, L["c3"]]), np.zeros(3), np.zeros(3))
    R, p = np.eye(3), np.zeros(3)
    positions, axes = np.empty((6, 3)), np.empty((6, 3))
    for i, (axis, link) in enumerate(zip(_AXES, links, strict=True)):
        p = p + R @ link
        positions[i], axes[i] = p, f["signs"][i] * (R @ _UNIT[axis])
        R = R @ _rotation(axis, theta[i])
    T_base_tool0 = np.eye(4)
    T_base_tool0[:3, :3], T_base_tool0[:3, 3] = R, p + R @ np.array([0.0, 0.0, L["c4"]])
    return positions, axes, T_base_tool0


def _num(v: float) -> str:
    """A length or angle for the URDF: 12 significant digits, no -0 and no 1e-17 noise."""
    v = 0.0 if abs(v) < 1e-12 else float(v)
    return f"{v:.12g}"


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def urdf_text(name: str) -> str:
    """The URDF (text) of robot ``name``: links ``base_link``, ``link_1``..``link_6``, ``tool0``."""
    f = FIGURES[name]
    positions, axes, T_base_tool0 = chain_at_zero(name)
    lower, upper = np.radians(f["lower_deg"]), np.radians(f["upper_deg"])
    links = ["base_link", *(f"link_{i}" for i in range(1, 7)), "tool0"]
    out = [
        '<?xml version="1.0"?>',
        f"<!-- Generated by tests/robot_models.py from the published OPW figures of {name}; do not edit. -->",
        f'<robot name="{name}">',
        *(f'  <link name="{link}"/>' for link in links),
    ]
    previous = np.zeros(3)
    for i in range(6):
        out += [
            f'  <joint name="joint_{i + 1}" type="revolute">',
            f'    <origin xyz="{_vec(positions[i] - previous)}" rpy="0 0 0"/>',
            f'    <parent link="{links[i]}"/>',
            f'    <child link="{links[i + 1]}"/>',
            f'    <axis xyz="{_vec(axes[i])}"/>',
            f'    <limit lower="{_num(lower[i])}" upper="{_num(upper[i])}" effort="0" velocity="1"/>',
            "  </joint>",
        ]
        previous = positions[i]
    out += [
        '  <joint name="joint_6-tool0" type="fixed">',
        f'    <origin xyz="{_vec(T_base_tool0[:3, 3] - positions[5])}" '
        f'rpy="{_vec(_rpy(T_base_tool0[:3, :3]))}"/>',
        '    <parent link="link_6"/>',
        '    <child link="tool0"/>',
        "  </joint>",
        "</robot>",
    ]
    return "\n".join(out) + "\n"


def write_all(directory: Path = DATA_DIR) -> list[Path]:
    """Write every robot's URDF into ``directory``; returns the paths written."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in NAMES:
        path = directory / f"{name}.urdf"
        path.write_text(urdf_text(name))
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_all():
        print(written)
