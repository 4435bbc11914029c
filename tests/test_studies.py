"""The four planning studies, each run once in its quick form from the command line.

Each study's table is read back from its CSV and checked for the qualitative result the
study exists to show; its Markdown must state question, setup and an answer whose numbers
are the table's.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import pytest

from pathcorr.cli import main
from studies import STUDIES

PNG_LIMIT = 200_000


def _read(out: Path) -> list[dict]:
    with (out / "table.csv").open(encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _num(row: dict, key: str) -> float:
    return float(row[key]) if row[key] else math.nan


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """``run(name) -> (out, rows)``: each study's quick run from the CLI, once per module."""
    done: dict[str, tuple[Path, list[dict]]] = {}

    def run(name: str) -> tuple[Path, list[dict]]:
        if name not in done:
            out = tmp_path_factory.mktemp(name)
            assert main(["study", name, "--quick", "--out", str(out), "--seed", "5"]) == 0
            done[name] = out, _read(out)
        return done[name]

    return run


@pytest.mark.parametrize("name", sorted(STUDIES))
def test_outputs_and_text(studies, name: str) -> None:
    out, rows = studies(name)
    assert rows, f"{name}: empty table"
    for file in ("table.csv", "table.md", "figure.png", "README.md"):
        assert (out / file).stat().st_size > 0
    assert (out / "figure.png").stat().st_size < PNG_LIMIT
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "README.md").read_text(encoding="utf-8")
    for heading in ("## Question", "## Setup", "## Answer", "## Table"):
        assert heading in text
    assert f"pathcorr study {name} --quick --seed 5" in text
    answer = text.split("## Answer")[1].split("![figure]")[0]
    assert answer.count("\n- ") >= 2


def test_density_more_points_lower_the_error_until_the_floor(studies) -> None:
    out, rows = studies("density")
    for length in {r["L [mm]"] for r in rows}:
        at = [r for r in rows if r["L [mm]"] == length]
        even = sorted((r for r in at if r["layout"] == "even"), key=lambda r: _num(r, "points per m"))
        rms = [_num(r, "RMS correction error [mm]") for r in even]
        assert all(b < a for a, b in zip(rms, rms[1:], strict=False)), rms
        reference = next(r for r in at if r["layout"] == "10 ms reference")
        assert _num(reference, "RMS correction error [mm]") < rms[-1]
        # the application robots' accuracy is a floor no density removes: 2.45 * 0.5 mm / sqrt(3)
        worst = [_num(r, "worst error @95% incl. robot [mm]") for r in at]
        assert min(worst) > 0.70
        planned = next(r for r in at if r["layout"] == "planner")
        even_ok = next(r for r in at if r["layout"] == "even, meets target")
        assert _num(planned, "worst error @95% incl. robot [mm]") <= 1.0 + 1e-6
        assert int(planned["points"]) <= int(even_ok["points"])
    checked = [r for r in rows if r["Monte-Carlo RMS [mm]"]]
    assert checked
    for r in checked:  # the simulator agrees with the predicted error (few runs: loose)
        assert _num(r, "Monte-Carlo RMS [mm]") == pytest.approx(_num(r, "RMS correction error [mm]"), rel=0.3)
    answer = (out / "README.md").read_text(encoding="utf-8")
    assert f"{_num(checked[0], 'RMS correction error [mm]'):.3f}"[:4] in answer or "agrees" in answer


def test_compensation_helps_when_zones_are_non_zero(studies) -> None:
    out, rows = studies("compensation")
    flyby = [r for r in rows if r["motion"] == "fly-by"]
    exact = next(r for r in flyby if _num(r, "zone [mm]") == 0.0)
    zoned = max(flyby, key=lambda r: _num(r, "zone [mm]"))
    assert _num(zoned, "eq. 7 RMS [mm]") > 1.5 * _num(zoned, "eq. 8 RMS [mm]")
    assert _num(exact, "eq. 7 RMS [mm]") == pytest.approx(_num(exact, "eq. 8 RMS [mm]"), rel=0.05)
    stop = next(r for r in rows if r["motion"] == "stop")
    assert _num(stop, "run time [s]") > _num(zoned, "run time [s]")
    assert f"{_num(zoned, 'eq. 7 RMS [mm]'):.3f} mm" in (out / "README.md").read_text(encoding="utf-8")


def test_robots_absolute_accuracy_dominates_and_joint_recovers(studies) -> None:
    out, rows = studies("robots")

    def rms(program, applier, estimator, scenario="clean sensor"):
        return next(_num(r, "RMS error [mm]") for r in rows if r["scenario"] == scenario
                    and r["program"] == program and r["applied by"] == applier
                    and r["corrections"] == estimator)

    def pooled(applier, estimator, scenario="clean sensor"):  # RMS over all programs' points
        points = {"weld": 66, "clean": 13, "inspect": 20}
        total = sum(n * rms(p, applier, estimator, scenario) ** 2 for p, n in points.items())
        return math.sqrt(total / sum(points.values()))

    for program in {r["program"] for r in rows}:  # the robot's absolute accuracy adds, everywhere
        assert rms(program, "application robot", "joint estimate") > rms(program, "measuring robot",
                                                                         "joint estimate")
    corrupt = "5 % failed, 2 % outliers"
    for scenario in ("clean sensor", corrupt):  # the joint estimate predicts between the points
        assert pooled("measuring robot", "joint estimate", scenario) < \
            pooled("measuring robot", "eq. 8, nearest point", scenario)


def test_estimators_joint_reaches_the_bound(studies) -> None:
    out, rows = studies("estimators")

    def get(where, estimator, scenario="clean sensor"):
        return next(_num(r, "RMS error [mm]") for r in rows if r["scenario"] == scenario
                    and r["where"] == where and r["estimator"] == estimator and r["L [mm]"] == "100")

    joint, bound = get("correction points", "joint estimate"), get("correction points", "bound")
    assert joint / bound == pytest.approx(1.0, abs=0.2)
    assert get("correction points", "frame shift only") > 3 * joint
    assert get("application points", "joint estimate") < get("application points", "eq. 8")
    assert get("application points", "joint estimate") == pytest.approx(get("application points", "bound"),
                                                                        rel=0.2)
    text = (out / "README.md").read_text(encoding="utf-8")
    # the answer quotes the table's figures (each side rounded on its own: compare to 1e-4 mm)
    said = re.search(r"the joint estimate is ([0-9.]+) mm RMS.*the bound is ([0-9.]+) mm", text)
    assert said, text
    assert float(said.group(1)) == pytest.approx(joint, abs=1e-4)
    assert float(said.group(2)) == pytest.approx(bound, abs=1e-4)


def test_unknown_study_lists_the_valid_ones(capsys) -> None:
    assert main(["study", "nope", "--quick"]) == 1
    err = capsys.readouterr().err
    assert "unknown study 'nope'" in err
    for name in STUDIES:
        assert name in err
