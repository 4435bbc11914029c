"""Where a soak run's server time goes: the station's phases, in this process (issue 21).

The soak's cell (the default cell at 2048 points per profile), a station trained by the
simulated measurement robot, with its archive (a temporary directory) as ``pathcorr serve``
has it; then ``--runs`` measurement runs straight through the station (no server, no
network). Prints the CPU milliseconds per run (``time.process_time``: all threads of this
process, zarr's I/O thread included) of each phase of ``Station.run_end``:

* the simulated sensor's profiles (``SensorSource.run_profiles``: the simulator, which a
  real cell does not run);
* coding them at the archive's resolution (``as_stored``, the profiles the features are
  extracted from);
* the pipeline (``process_run``: features, eq. 8, the joint estimate, the tables);
* the archive write (``StationArchive.record``: profile coding again, the run node and its
  ``pipeline`` result).

Run: ``python -m benchmarks.soak_phases [--runs N] [--points P]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import pathcorr.correction.station as station_module
from benchmarks.soak import soak_cell_text
from pathcorr.archive import open_archive
from pathcorr.archive.recorder import StationArchive
from pathcorr.cell.loader import parse_cell_text
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.texttables import table

PHASES = ("simulated sensor: profiles", "profiles as stored", "pipeline: features .. tables",
          "archive write")


def _timed(cpu: dict[str, float], name: str, f: Callable) -> Callable:
    def g(*args, **kwargs):
        t = time.process_time()
        try:
            return f(*args, **kwargs)
        finally:
            cpu[name] += time.process_time() - t
    return g


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50, help="measurement runs timed (default 50)")
    ap.add_argument("--points", type=int, default=2048, help="points per profile (default 2048)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="soak-phases-") as tmp:
        text = soak_cell_text(args.points)
        cell_path = Path(tmp) / "soak.toml"
        cell_path.write_text(text, encoding="utf-8")
        cell = parse_cell_text(text, str(cell_path))
        sensor = SimulatedSensor(cell, 1)
        station = train_station(cell, sensor)
        recorder = StationArchive(open_archive(Path(tmp) / "a.zarr", mode="a"), cell, text)
        cpu: dict[str, float] = defaultdict(float)
        sensor.run_profiles = _timed(cpu, PHASES[0], sensor.run_profiles)
        station.on_run = _timed(cpu, PHASES[3], recorder.record)
        saved = station_module.as_stored, station_module.process_run
        station_module.as_stored = _timed(cpu, PHASES[1], saved[0])
        station_module.process_run = _timed(cpu, PHASES[2], saved[1])
        try:
            measure(station, sensor, "WO-0")  # warm-up: the caches filled
            cpu.clear()
            wall, total = time.perf_counter(), time.process_time()
            for k in range(1, args.runs + 1):
                measure(station, sensor, f"WO-{k}")
            wall, total = time.perf_counter() - wall, time.process_time() - total
        finally:
            station_module.as_stored, station_module.process_run = saved
    n = args.runs
    rows = [[name, f"{cpu[name] / n * 1e3:.1f}"] for name in PHASES]
    rows.append(["rest of run_end", f"{(total - sum(cpu.values())) / n * 1e3:.1f}"])
    rows.append(["total CPU", f"{total / n * 1e3:.1f}"])
    print(f"{n} runs of {len(cell.measurement.points)} points, {args.points} per profile, in this "
          f"process: {wall / n * 1e3:.0f} ms wall per run")
    print(table(["phase", "CPU ms per run"], rows))


if __name__ == "__main__":
    main()
