"""Cross-section construction: defaults, validation, geometry of each kind."""

import math

import numpy as np
import pytest

from pathcorr.errors import SensorError
from pathcorr.sensor import SECTION_KINDS, build_section, section_params


@pytest.mark.parametrize("kind", SECTION_KINDS)
def test_defaults_build_and_are_read_only(kind):
    section = build_section(kind, {})
    assert section.kind == kind
    assert dict(section.params) == section_params(kind)
    assert section.polyline.ndim == 2 and section.polyline.shape[1] == 2
    assert np.all(np.isfinite(section.polyline))
    with pytest.raises(ValueError):
        section.polyline[0, 0] = 1.0
    # Every kind has its feature point on the polyline's corner at the origin or, for the
    # V-groove with a gap, at the apex where the bevel lines meet.
    assert np.all(np.abs(section.polyline).max(axis=0) <= section.params["extent"] + 1e-12)


def test_unknown_kind_and_param_list_choices():
    with pytest.raises(SensorError, match="valid choices: fillet, lap, step, vgroove"):
        build_section("butt", {})
    with pytest.raises(SensorError, match="valid choices: extent, height, side"):
        build_section("step", {"depth": 0.001})
    with pytest.raises(SensorError, match="side"):
        build_section("step", {"side": 0.5})
    with pytest.raises(SensorError, match="> 0"):
        build_section("vgroove", {"depth": -0.001})
    with pytest.raises(SensorError, match="number"):
        build_section("lap", {"thickness": "2 mm"})
    with pytest.raises(SensorError):
        section_params("weld")


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_step_geometry(side):
    poly = build_section("step", {"height": 0.004, "side": side}).polyline
    assert np.allclose(poly[1], [0.0, 0.0])  # pivot: upper corner at the origin
    assert np.allclose(poly[2], [0.0, -0.004])  # flank foot
    assert np.sign(poly[0, 0]) == side  # upper surface on `side`
    assert np.sign(poly[3, 0]) == -side and poly[3, 1] == -0.004


def test_vgroove_apex_is_where_the_bevels_meet():
    p = {"depth": 0.005, "angle": math.radians(70.0), "gap": 0.002}
    poly = build_section("vgroove", p).polyline
    (a1, b1), (a2, b2) = (poly[1], poly[2]), (poly[6], poly[5])
    # Lines a1->b1 and a2->b2 intersect at the origin: both are collinear with it.
    for a, b in ((a1, b1), (a2, b2)):
        assert abs(a[0] * b[1] - a[1] * b[0]) < 1e-15
    top = poly[0, 1]
    assert math.isclose(top - poly[2, 1], 0.005)
    half = math.atan2(abs(a1[0] - b1[0]), a1[1] - b1[1])
    assert math.isclose(2 * half, math.radians(70.0))


def test_fillet_wall_angle():
    poly = build_section("fillet", {"wall_angle": math.radians(60.0), "side": -1.0}).polyline
    base, wall = poly[0] - poly[1], poly[2] - poly[1]
    cos = base @ wall / np.linalg.norm(base) / np.linalg.norm(wall)
    assert math.isclose(math.degrees(math.acos(cos)), 60.0)
    assert base[0] < 0.0  # side -1: base plate at negative y


def test_lap_gap_adds_the_cavity():
    assert build_section("lap", {}).polyline.shape[0] == 4
    poly = build_section("lap", {"gap": 0.0005, "thickness": 0.002}).polyline
    assert poly.shape[0] == 6 and math.isclose(poly[-1, 1], -0.0025)
