"""The text report of a simulated line job: per station its pose, re-finds and tables.

For every downstream station: the estimated pose correction with its 1-sigma, one line per
re-find (status, leave-one-out norm, the smallest gross error it would be flagged at), the
pose DOFs the re-finds cannot see, the station's correction table of each program row by
row, and the applied errors of the three ways to the tables (re-find, carry, full
re-measurement) against the simulator's truth.
"""

from __future__ import annotations

import numpy as np

from pathcorr.simulation.line_job import METHODS, LineJob, LineRun, ProgramScore
from pathcorr.texttables import table


def _rms_mm(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(v)) * 1e3) if v.size else float("nan")


def _applied(score: ProgramScore) -> tuple[float, float, int]:
    ok = np.isfinite(score.sq_error)
    return _rms_mm(score.sq_error[ok]), _rms_mm(score.variance[ok]), int(ok.sum())


def table_rows(tab) -> str:
    """One program's correction table: point, status, correction (mm, deg) in its frame, 1-sigma."""
    rows = [[r.name, r.status, *(r.correction[:3] * 1e3), *np.degrees(r.correction[3:]), r.sigma * 1e3]
            for r in tab.rows]
    return table(["point", "status", "x [mm]", "y [mm]", "z [mm]", "rx [deg]", "ry [deg]", "rz [deg]",
                  "1-sigma [mm]"], rows)


def line_text(job: LineJob, run: LineRun, rows: bool = True) -> str:
    """The report of one work object down the line (``rows``: print every table row)."""
    line = job.line
    out = [f"line {line.name!r}, seed {job.seed}, work object {run.workobject}: "
           f"{len(line.stations)} stations, measured at {line.stations[0].name!r}", ""]
    first = line.stations[0]
    out.append(f"station {first.name!r} (measurement): programs {', '.join(first.programs)}")
    for p, score in run.measurement_scores.items():
        obs, pred, n = _applied(score)
        out.append(f"  {p}: applied error RMS {obs:.3f} mm, predicted {pred:.3f} mm ({n} rows)")
        if rows:
            out += ["", table_rows(run.measurement_tables[p]), ""]
    for st_run in run.stations:
        st = line.station(st_run.station)
        est = st_run.estimate
        sig = np.sqrt(np.diag(est.T_cov))
        out += ["", f"station {st.name!r}: programs {', '.join(st.programs)}; pose correction "
                f"[{', '.join(f'{v * 1e3:.3f}' for v in est.theta[:3])}] mm "
                f"(1-sigma [{', '.join(f'{v * 1e3:.3f}' for v in sig[:3])}]), "
                f"[{', '.join(f'{np.degrees(v):.3f}' for v in est.theta[3:])}] deg "
                f"(1-sigma [{', '.join(f'{np.degrees(v):.3f}' for v in sig[3:])}]); "
                f"solve {est.solve_time * 1e3:.1f} ms"]
        refs = [[r.name, r.kind, r.feature, r.at * 1e3, r.robot, est.status[j], est.predictive_norm[j],
                 est.detectable[j] * 1e3] for j, r in enumerate(st.refinds)]
        out.append(table(["re-find", "kind", "feature", "at [mm]", "robot", "status", "LOO norm",
                          "flagged beyond [mm]"], refs))
        if st_run.refused:
            out.append(f"  refused: {st_run.refused}: every row rejected")
        if est.unobservable:
            how = "the station stops: no corrections" if est.stopped else "taken from the fixture prior"
            out.append(f"  unobservable: {', '.join(est.unobservable)} ({est.reason}; {how})")
        else:
            out.append("  every pose DOF seen by the re-finds")
        score_rows = []
        for p in st.programs:
            for m in METHODS:
                if m in st_run.scores:
                    obs, pred, n = _applied(st_run.scores[m][p])
                    score_rows.append([p, m, obs, pred, n])
        out += [table(["program", "tables from", "applied error RMS [mm]", "predicted [mm]", "rows"],
                      score_rows)]
        if rows:
            for p in st.programs:
                out += ["", f"table {p} (robot {st_run.tables['refind'][p].robot}, re-found):",
                        table_rows(st_run.tables["refind"][p])]
    return "\n".join(out)
