"""Soak benchmark: a server as a plant runs it, for many runs (issue 21).

Starts ``pathcorr serve`` in its own process (the default cell with 2048-point profiles, the
simulator as sensor, an archive in a temporary directory or ``--archive``), then over
loopback TCP one measurement robot trains every point once and runs measurement runs back
to back (42 points each, work objects ``WO-000001``, ...), while ``--apps`` application-robot
sessions (the cell's application robots, in turn) ask for STATUS and the corrections of the
latest run, and every 10th request the corrections of a work object measured long enough
ago to have left the server's memory (served from the archive: its run id is checked).
Prints the server's resident memory (VmRSS) after the warm-up runs and at the end, requests
served, errors, the archive's bytes per run (``runs du``), and where a run's time goes after
the warm-up: runs/min, the wall time of sending a run's points and of waiting for its
corrections (STATUS every ``--poll`` s), the CPU seconds of the server process and of this
one (the simulated robots).

Run: ``python -m benchmarks.soak [--runs N] [--warmup W] [--apps K] [--poll S] [--app-pause S]``;
acceptance over 10,000 runs: RSS at the end within 5 % of after 500 runs, 0 errors, <= 150 kB
per run.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from pathcorr.archive import open_archive
from pathcorr.archive.retention import disk_usage
from pathcorr.archive.summaries import usage_text
from pathcorr.cell.loader import default_cell_path, parse_cell_text
from pathcorr.geometry import pose_to_kuka
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, TcpLink
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.simulation.runs import plan_measurement
from pathcorr.texttables import table

ROOT = Path(__file__).resolve().parents[1]


def soak_cell_text(points: int) -> str:
    """The default cell with ``points`` per profile, any free port."""
    text = default_cell_path().read_text(encoding="utf-8")
    text = re.sub(r"points_per_profile = \d+", f"points_per_profile = {points}", text)
    return re.sub(r"(\[interface\][^\[]*?)port = \d+", r"\1port = 0", text, count=1)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def own_cpu_seconds() -> float:
    """User + system CPU seconds of this process (the simulated robots) so far."""
    t = os.times()
    return t.user + t.system


def wait_ready(client: Client, workobject: str, poll: float, timeout: float = 300.0) -> m.Status:
    """STATUS every ``poll`` s until the run of ``workobject`` is READY or FAILED."""
    deadline = time.monotonic() + timeout
    while True:
        status = client.status()
        if status.run_state in (m.RunState.READY, m.RunState.FAILED) and status.workobject == workobject:
            return status
        if time.monotonic() > deadline:
            raise TimeoutError(f"run of {workobject} not finished after {timeout:.0f} s")
        time.sleep(poll)


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid``, MB (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for process {pid}")


class Shared:
    """What the robots share: the work objects measured (-> run id), counters, errors."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.runs: dict[str, int] = {}
        self.order: list[str] = []
        self.requests = 0
        self.archived = 0
        self.errors: list[str] = []
        self.stop = threading.Event()

    def error(self, text: str) -> None:
        with self.lock:
            if len(self.errors) < 20:
                print(f"soak: error: {text}", file=sys.stderr, flush=True)
            self.errors.append(text)


def app_robot(port: int, robot: str, programs: list[str], shared: Shared, behind: int,
              pause: float = 0.0) -> None:
    """An application robot: STATUS, latest corrections, and now and then an old work object's."""
    k = 0
    with Client(TcpLink("127.0.0.1", port)) as client:
        client.hello(robot)
        while not shared.stop.is_set():
            k += 1
            program = programs[k % len(programs)]
            try:
                if k % 10 == 0 and len(shared.order) > behind:
                    with shared.lock:
                        wo = shared.order[(k * 7919) % (len(shared.order) - behind)]
                        want = shared.runs[wo]
                    reply = client.corrections(robot, program, wo)
                    if (reply.workobject, reply.run_id) != (wo, want):
                        shared.error(f"{robot}: {wo}: got run {reply.run_id} of {reply.workobject}, "
                                     f"expected run {want}")
                    with shared.lock:
                        shared.archived += 1
                elif k % 2:
                    client.status()
                else:
                    reply = client.corrections(robot, program)
                    if not reply.rows:
                        shared.error(f"{robot}: {program}: no rows")
            except Exception as exc:  # noqa: BLE001  (counted: the benchmark's figure)
                shared.error(f"{robot}: {type(exc).__name__}: {exc}")
            with shared.lock:
                shared.requests += 1
            if pause:
                time.sleep(pause)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000, help="measurement runs (default 10000)")
    ap.add_argument("--warmup", type=int, default=500, help="runs before the first RSS figure (default 500)")
    ap.add_argument("--apps", type=int, default=7, help="application-robot sessions (default 7)")
    ap.add_argument("--points", type=int, default=2048, help="points per profile (default 2048)")
    ap.add_argument("--archive", default=None, help="archive directory (default: a temporary one)")
    ap.add_argument("--poll", type=float, default=0.01,
                    help="s between the measurement robot's STATUS polls after RUN_END (default 0.01)")
    ap.add_argument("--app-pause", type=float, default=0.0,
                    help="s each application robot waits between requests (default 0: none)")
    args = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory(prefix="soak-")
    cell_path = Path(tmp.name) / "soak.toml"
    cell_path.write_text(soak_cell_text(args.points), encoding="utf-8")
    cell = parse_cell_text(cell_path.read_text(encoding="utf-8"), str(cell_path))
    archive = args.archive or str(Path(tmp.name) / "archive.zarr")
    proc = subprocess.Popen([sys.executable, "-m", "pathcorr.cli", "serve", "--cell", str(cell_path),
                             "--archive", archive], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    try:
        port = next(int(m.group(1)) for line in proc.stdout
                    if (m := re.search(r"listening on tcp [\d.]+:(\d+)", line)))
        _soak(proc.pid, port, cell, archive, args)
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        tmp.cleanup()


def _soak(pid: int, port: int, cell, archive: str, args: argparse.Namespace) -> None:
    shared = Shared()
    start = time.monotonic()
    samples: list[list[object]] = [["started", 0, f"{rss_mb(pid):.0f}", 0, 0]]
    plan = plan_measurement(cell)
    with Client(TcpLink("127.0.0.1", port)) as meas:
        first = measurement_robot(meas, cell, "WO-000001", wait=300.0)  # trains, then run 1
        shared.runs["WO-000001"], shared.order = first.run_id, ["WO-000001"]
        behind = cell.interface.runs_in_memory + 2
        apps = [threading.Thread(target=app_robot, daemon=True, args=(
            port, robot, [a.name for a in cell.applications if a.robot == robot], shared, behind,
            args.app_pause)) for robot in [a.robot for a in cell.applications] * args.apps][: args.apps]
        for t in apps:
            t.start()
        trigger, split = 10_000, Split(pid)
        for k in range(2, args.runs + 1):
            wo = f"WO-{k:06d}"
            t0 = time.perf_counter()
            meas.run_begin(wo)
            for no, (p, T) in enumerate(zip(cell.measurement.points, plan.reported, strict=True), 1):
                trigger += 1
                meas.measure_point(pose_to_kuka(T), trigger, no, p.name)
            meas.run_end()
            t1 = time.perf_counter()
            status = wait_ready(meas, wo, args.poll)
            split.add(t1 - t0, time.perf_counter() - t1)
            if status.run_state.name != "READY":
                shared.error(f"run of {wo}: {status.run_state.name}")
            with shared.lock:
                shared.runs[wo] = status.run_id
                shared.order.append(wo)
            if k == args.warmup:
                split = Split(pid)  # the time split is of the runs after the warm-up
            if k == args.warmup or k == args.runs or k % max(args.runs // 10, 1) == 0:
                samples.append([f"after run {k}", k, f"{rss_mb(pid):.0f}", shared.requests,
                                len(shared.errors)])
                print(f"soak: run {k}: RSS {samples[-1][2]} MB, {shared.requests} requests, "
                      f"{len(shared.errors)} errors, {time.monotonic() - start:.0f} s", flush=True)
        shared.stop.set()
        for t in apps:
            t.join(timeout=30)
    seconds = time.monotonic() - start
    print(table(["when", "runs", "server RSS [MB]", "requests", "errors"], samples))
    warm = next((float(s[2]) for s in samples if s[1] == args.warmup), None)
    end = float(samples[-1][2])
    print(f"\n{args.runs} runs in {seconds:.0f} s; {shared.requests} application requests "
          f"({shared.archived} of an old work object, served from the archive); {len(shared.errors)} errors")
    if warm is not None:
        print(f"RSS at the end {end:.0f} MB vs {warm:.0f} MB after {args.warmup} runs: "
              f"{100 * (end - warm) / warm:+.1f} %")
    print("\n" + split.text())
    usage = disk_usage(open_archive(archive))
    print("\n" + usage_text(archive, usage))


class Split:
    """Where the measurement runs' wall time goes, and the CPU seconds of the two processes."""

    def __init__(self, server_pid: int) -> None:
        self.pid, self.runs, self.send, self.wait = server_pid, 0, 0.0, 0.0
        self.t0, self.server0, self.robots0 = time.perf_counter(), cpu_seconds(server_pid), own_cpu_seconds()

    def add(self, send: float, wait: float) -> None:
        self.runs, self.send, self.wait = self.runs + 1, self.send + send, self.wait + wait

    def text(self) -> str:
        n, wall = max(self.runs, 1), time.perf_counter() - self.t0
        server, robots = cpu_seconds(self.pid) - self.server0, own_cpu_seconds() - self.robots0
        rows = [["wall", f"{wall / n * 1e3:.0f}"],
                ["  run_begin, 42 x MEASURE_POINT, run_end", f"{self.send / n * 1e3:.0f}"],
                ["  then until READY (STATUS polls)", f"{self.wait / n * 1e3:.0f}"],
                ["server process CPU", f"{server / n * 1e3:.0f}"],
                ["robots' process CPU (1 measurement + apps)", f"{robots / n * 1e3:.0f}"]]
        return (f"{self.runs} runs after the warm-up: {60 * self.runs / max(wall, 1e-9):.1f} runs/min; "
                f"load average {os.getloadavg()[0]:.1f}\n" + table(["per run", "ms"], rows))


if __name__ == "__main__":
    main()
