"""The any-cell Monte-Carlo: acceptance statistics over the shipped cells and random cells.

``python -m studies.anycell [--runs M] [--generated N] [--generated-runs K] [--seed S] [--located]``
prints one row per cell (:func:`pathcorr.simulation.calibration.calibrate`): the pooled
observed / predicted RMS of the joint estimate at the correction points, the worst feature
kind, per application program the applied 3-D error against its predicted 3-D 1-sigma and
the fraction of applied rows beyond 3 sigma, then every failure (cell, run, point, reason).
``--cli-seeds N`` instead runs ``pathcorr run`` on the shipped cells for seeds 1..N and
prints each run's exit code and flagged points. Acceptance (issue 15): ratio in
[0.85, 1.15], per kind in [0.8, 1.25], per program in [0.8, 1.25], at most 1 % of applied
rows beyond 3 sigma. ``--located`` measures every work object by the pre-locating design
(:func:`pathcorr.simulation.controller.measure_located`) instead of one run at the taught poses.
"""

from __future__ import annotations

import argparse
import re

import numpy as np

from pathcorr.cell.loader import default_cell_path, load_cell
from pathcorr.simulation.calibration import CellCalibration, calibrate
from pathcorr.simulation.random_cell import random_cell
from pathcorr.texttables import table

SHIPPED = ("default", "upright-panel-irb2400", "frame-rail-kr210", "floor-pan-m20ia")
"""The cells under cells/ the harness runs (file stems)."""
CELLS_DIR = default_cell_path().parent
ROBOT_DRAWS = 4
"""Application robots of their class applying each run's tables (``calibrate``'s ``robot_draws``)."""
"""The shipped cells: installed beside the embedded default (package data), or the checkout's."""


def within(c: CellCalibration) -> bool:
    """Whether ``c`` meets every acceptance bound of issue 15."""
    kinds = all(0.8 <= v <= 1.25 for v in c.per_kind.values())
    progs = all(0.8 <= p.ratio <= 1.25 for p in c.programs if p.rows)
    return bool(0.85 <= c.ratio <= 1.15 and kinds and progs and not c.beyond > 0.01 and c.runs > 0)


def row(label: str, c: CellCalibration) -> list[str]:
    """One table row of a cell's statistics."""
    worst = max(
        c.per_kind.items(),
        key=lambda kv: abs(np.log(kv[1])) if np.isfinite(kv[1]) else np.inf,
        default=("-", float("nan")),
    )
    progs = " ".join(
        f"{p.program} {p.ratio:.2f}/{p.rows}" + (f"(-{p.skipped})" if p.skipped else "")
        + (f" [flagged {p.flagged_ratio:.2f}/{p.flagged_rows}]" if p.flagged_rows else "")
        for p in c.programs
    )
    return [
        label,
        c.cell,
        str(c.points),
        str(c.runs),
        f"{c.observed_rms * 1e3:.3f}",
        f"{c.predicted_rms * 1e3:.3f}",
        f"{c.ratio:.2f}",
        f"{c.z_rms:.2f}",
        f"{worst[0]} {worst[1]:.2f}",
        progs,
        f"{100 * c.beyond:.2f}",
        f"{c.training_scale:.2f}" + (" FLAG" if c.training_flagged else ""),
        str(len(c.failures)),
        "yes" if within(c) else "NO",
    ]


HEADER = [
    "cell",
    "name",
    "points",
    "runs",
    "obs [mm]",
    "pred [mm]",
    "obs/pred",
    "z rms",
    "worst kind",
    "programs obs/pred / applied rows (-not applied) [flagged rows applied as if ok]",
    ">3sig [%]",
    "training",
    "failures",
    "within",
]


def cli_sweep(cells: list[str], seeds: int) -> int:
    """``pathcorr run --cell C --no-archive --seed S`` for S in 1..seeds, in-process; prints per
    run the exit code, the error and every correction point with a flag; returns the failures."""
    import contextlib
    import io

    from pathcorr.cli import main as cli_main

    bad = 0
    for name in cells:
        for seed in range(1, seeds + 1):
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = cli_main(
                    ["run", "--cell", str(CELLS_DIR / f"{name}.toml"), "--no-archive", "--seed", str(seed)]
                )
            names = {p.name for p in load_cell(CELLS_DIR / f"{name}.toml").measurement.points}
            text = out.getvalue().splitlines()
            head = next((k for k, line in enumerate(text) if line.split()[-1:] == ["flags"]), None)
            flagged = []
            if head is not None:  # the flags column starts where the rule under its header does
                start = [m.start() for m in re.finditer(r"-+", text[head + 1])][-1]
                for line in text[head + 2 :]:
                    if not line.strip() or line.split()[0] not in names:
                        break
                    if line[start:].strip() != "-":
                        flagged.append(f"{line.split()[0]}: {line[start:].strip()}")
            bad += code != 0
            print(
                f"{name} seed {seed}: exit {code} {err.getvalue().strip()} "
                f"flagged: {'; '.join(flagged) or '-'}",
                flush=True,
            )
    return bad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.anycell", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="work objects per shipped cell")
    parser.add_argument("--generated", type=int, default=20, help="number of random cells")
    parser.add_argument("--generated-runs", type=int, default=6, help="work objects per random cell")
    parser.add_argument("--seed", type=int, default=20261217)
    parser.add_argument("--cells", nargs="*", default=list(SHIPPED), help="shipped cells (file stems)")
    parser.add_argument("--robot-draws", type=int, default=ROBOT_DRAWS,
                        help="application robots of their class applying each run's tables")
    parser.add_argument("--located", action="store_true",
                        help="measure each work object by the pre-locating design (two runs)")
    parser.add_argument(
        "--cli-seeds",
        type=int,
        default=0,
        help="instead: run 'pathcorr run' on the shipped cells for seeds 1..N",
    )
    args = parser.parse_args(argv)
    if args.cli_seeds:
        failed = cli_sweep(args.cells, args.cli_seeds)
        print(f"{failed} of {len(args.cells) * args.cli_seeds} runs exited non-zero")
        return 0
    rows, failures = [], []
    results = [
        (name, calibrate(load_cell(CELLS_DIR / f"{name}.toml"), args.runs, seed=args.seed,
                         located=args.located, robot_draws=args.robot_draws))
        for name in args.cells
    ]
    for k in range(args.generated):
        cell = random_cell(np.random.default_rng([args.seed, k]))
        results.append((f"random {k}", calibrate(cell, args.generated_runs, seed=args.seed + k,
                                                   located=args.located, robot_draws=args.robot_draws)))
    for label, c in results:
        rows.append(row(label, c))
        failures.extend(f"{label} ({c.cell}): {f}" for f in c.failures)
        print(" | ".join(rows[-1]), flush=True)
    print()
    print(table(HEADER, rows))
    print(f"\n{sum(within(c) for _, c in results)} of {len(results)} cells within every bound")
    print(f"failures ({len(failures)}):")
    for f in failures:
        print(f"  {f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
