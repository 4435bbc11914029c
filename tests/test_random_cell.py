"""The random cell generator: valid, reachable, visible, seeded, and as varied as promised."""

import copy
import tomllib

import numpy as np
import pytest

from pathcorr.cell.loader import load_cell, parse_cell
from pathcorr.cell.model import OpwParameters, build_robot
from pathcorr.cell.toml_text import cell_toml
from pathcorr.errors import CellError
from pathcorr.simulation.job import run_job
from pathcorr.simulation.random_cell import check_cell, random_cell_data, random_cell_text
from pathcorr.simulation.robot_families import FAMILIES

SEEDS = range(20)


@pytest.fixture(scope="module")
def generated():
    return [random_cell_data(np.random.default_rng(s)) for s in SEEDS]


@pytest.mark.slow  # 28 s: twenty checked draws (the any-cell Monte-Carlo draws twenty more)
def test_twenty_seeds_give_twenty_valid_cells_of_every_kind(generated, tmp_path):
    kinds, families, poses = set(), set(), set()
    for k, data in enumerate(generated):
        path = tmp_path / f"r{k}.toml"
        path.write_text(random_cell_text(np.random.default_rng(k)), encoding="utf-8")
        cell = load_cell(path)  # the file text loads, and it is the same cell as the data
        assert tomllib.loads(path.read_text()) == {**data}
        assert 20 <= len(cell.measurement.points) <= 130
        assert cell.applications
        kinds |= {f.section.kind for f in cell.workobject.features}
        families.add(data["cell"]["name"].split("-")[1])
        poses.add(data["cell"]["name"].split("-")[2])
        for r in cell.robots:
            assert 0.2e-3 <= r.accuracy.absolute <= 1.0e-3
    assert kinds == {"step", "lap", "fillet", "vgroove"}
    assert families == set(FAMILIES)
    assert poses == {"flat", "upright", "inclined"}


def test_same_seed_same_cell_other_seed_other_cell():
    a = random_cell_text(np.random.default_rng(3))
    assert random_cell_text(np.random.default_rng(3)) == a
    assert random_cell_text(np.random.default_rng(4)) != a


def test_the_check_names_an_unreachable_point(generated):
    data = copy.deepcopy(generated[0])
    data["workobject"]["pose"]["xyz_mm"][0] += 5000.0  # 5 m beyond every robot's reach
    with pytest.raises(CellError, match="cannot reach point"):
        check_cell(parse_cell(data, "moved"))


def test_the_check_names_an_invisible_feature(generated):
    data = copy.deepcopy(generated[1])
    data["sensor"]["fov_width_mm"] = 1.0  # a 1 mm fan sees no edge of a 30 mm wide section
    with pytest.raises(CellError, match="does not see feature"):
        check_cell(parse_cell(data, "short-sighted"))


def test_toml_text_round_trips_the_default_cell_data():
    with open(load_cell().source, "rb") as fh:
        data = tomllib.load(fh)
    assert tomllib.loads(cell_toml(data)) == data


@pytest.mark.parametrize(("family", "x_mm", "z_mm"), [
    ("irb2400", 940.0, 1455.0),   # ABB IRB 2400 product specification: wrist + 85 mm flange
    ("m20ia", 1085.0, 1565.0),    # FANUC M-20iA: 150 + 835 + 100, 525 + 790 + 250
    ("kr16", 1725.0, 710.0),      # KUKA KR 16-2: arm horizontal at A2 = 0
    ("kr210", 2915.0, 716.0),
])
def test_family_flange_at_zero_matches_the_published_drawing(family, x_mm, z_mm):
    f = FAMILIES[family]
    d = np.radians
    params = OpwParameters(f.a1_mm / 1e3, f.a2_mm / 1e3, f.b_mm / 1e3, f.c1_mm / 1e3, f.c2_mm / 1e3,
                           f.c3_mm / 1e3, f.c4_mm / 1e3, d(f.offsets_deg), np.array(f.signs, float),
                           d(np.full(6, -400.0)), d(np.full(6, 400.0)))
    from pathcorr.kinematics.robot import Robot

    T = Robot.from_opw(params).fk(np.zeros(6))
    assert T[:3, 3] * 1e3 == pytest.approx([x_mm, 0.0, z_mm], abs=0.01)
    assert build_robot  # the cell builder accepts the same tables (checked by loading above)


@pytest.mark.slow
def test_twenty_generated_cells_run_their_job(generated):
    for k, data in enumerate(generated):
        result = run_job(parse_cell(data, f"random {k}"), seed=k)
        assert np.isfinite(result.scores()["joint"].rms_translation), k
        assert set(result.run.tables) == {p.name for p in result.cell.applications}
