"""Benchmark: request/response round trips of the robot-interface server on loopback TCP.

Starts ``pathcorr serve`` (the default cell, the simulator as sensor) in its own process,
trains the cell and performs one measurement run through it with the reference client,
then measures round trips per second and p50/p99 latency for 1 and 4 concurrent robots
(raw asyncio clients, stop and wait, one connection each) for STATUS_REQUEST and for a
CORRECTIONS_REQUEST of one point. The floor, in the same run: a bare asyncio server in its
own process that answers every frame with the same reply bytes (same packet sizes, no
decoding, no session). Also the blocking reference client, one robot.
Each row is the best of ``--repeats`` measurements (the machine is shared). Then the timers
the tests check only by their behaviour, as measured on the wall clock: the server's
inter-byte timeout (a frame cut short is answered BAD_LENGTH) and the reference client's
reply timeout (a silent peer: NoReply after its retransmissions).
Run: ``python -m benchmarks.interface [--seconds S] [--repeats K]``; target for one robot:
>= 5,000 round trips/s and p99 <= 2 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.interface import messages as m
from pathcorr.interface.client import Client, NoReply, RequestFailed, TcpLink
from pathcorr.interface.codec import INTER_BYTE_TIMEOUT_S, encode
from pathcorr.simulation.robot_sim import measurement_robot
from pathcorr.texttables import table

ROOT = Path(__file__).resolve().parents[1]


class _Echo(asyncio.Protocol):
    """The floor: answer every complete frame with ``reply``, nothing else."""

    def __init__(self, reply: bytes) -> None:
        self.reply = reply
        self.buf = bytearray()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        self.buf += data
        while len(self.buf) >= 8 and len(self.buf) >= 10 + int.from_bytes(self.buf[6:8], "big"):
            del self.buf[:10 + int.from_bytes(self.buf[6:8], "big")]
            self.transport.write(self.reply)


async def _echo_server(reply: bytes) -> None:
    server = await asyncio.get_running_loop().create_server(lambda: _Echo(reply), "127.0.0.1", 0)
    print(f"listening on tcp 127.0.0.1:{server.sockets[0].getsockname()[1]}", flush=True)
    await server.serve_forever()


def _spawn(args: list[str]) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    for line in proc.stdout:
        found = re.search(r"listening on tcp [\d.]+:(\d+)", line)
        if found:
            return proc, int(found.group(1))
    raise RuntimeError(f"{' '.join(args)} did not start")


async def _robot(port: int, hello: bytes | None, frames: list[bytes], stop_at: float, out: list[int]) -> None:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    async def exchange(frame: bytes) -> None:
        writer.write(frame)
        head = await reader.readexactly(8)
        await reader.readexactly(int.from_bytes(head[6:8], "big") + 2)

    if hello is not None:
        await exchange(hello)
    i = 0
    while time.perf_counter() < stop_at:
        t0 = time.perf_counter_ns()
        await exchange(frames[i % len(frames)])
        out.append(time.perf_counter_ns() - t0)
        i += 1
    writer.close()


async def _load(port: int, hello: bytes | None, frames: list[bytes], robots: int,
                seconds: float) -> list[int]:
    out: list[int] = []
    stop_at = time.perf_counter() + 0.2
    await asyncio.gather(*[_robot(port, hello, frames, stop_at, []) for _ in range(robots)])  # warm-up
    stop_at = time.perf_counter() + seconds
    await asyncio.gather(*[_robot(port, hello, frames, stop_at, out) for _ in range(robots)])
    return out


def _row(what: str, latencies_ns: list[int], seconds: float) -> list[object]:
    lat = np.array(latencies_ns) / 1e3
    return [what, round(len(lat) / seconds), float(np.percentile(lat, 50)), float(np.percentile(lat, 99))]


def _best(port: int, hello: bytes, frames: list[bytes], robots: int, seconds: float, what: str,
          repeats: int) -> list[object]:
    """The least disturbed of ``repeats`` measurements (highest rate): the machine is shared."""
    runs = [_row(what, asyncio.run(_load(port, hello, frames, robots, seconds)), seconds)
            for _ in range(repeats)]
    return max(runs, key=lambda r: r[1])


def _reference_client(port: int, seconds: float) -> list[int]:
    out = []
    with Client(TcpLink("127.0.0.1", port)) as c:
        stop_at = time.perf_counter() + seconds
        while time.perf_counter() < stop_at:
            t0 = time.perf_counter_ns()
            c.status()
            out.append(time.perf_counter_ns() - t0)
    return out


def _inter_byte(port: int) -> float:
    """Seconds from the last byte of a frame cut short to the server's answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(encode(m.Hello("bench"), 7)[:11])
        t0 = time.perf_counter()
        if not sock.recv(100):
            raise RuntimeError("the server closed instead of answering a frame cut short")
        return time.perf_counter() - t0


def _client_gives_up(reply_timeout: float, retransmissions: int) -> float:
    """Seconds until the reference client raises NoReply against a peer that never answers."""
    with socket.create_server(("127.0.0.1", 0)) as silent:
        with Client(TcpLink("127.0.0.1", silent.getsockname()[1]), reply_timeout=reply_timeout,
                    retransmissions=retransmissions) as c:
            t0 = time.perf_counter()
            try:
                c.status()
            except NoReply:
                return time.perf_counter() - t0
    raise RuntimeError("a silent peer answered")


def _timers(port: int, repeats: int) -> list[list[object]]:
    """Configured against measured (median of ``repeats``) for the interface's timers."""
    rows = []
    for what, configured, measure in (
        ("server inter-byte timeout: frame cut short -> BAD_LENGTH", INTER_BYTE_TIMEOUT_S,
         lambda: _inter_byte(port)),
        ("client: 1 + 2 retransmissions x 0.1 s reply timeout -> NoReply", 0.3,
         lambda: _client_gives_up(0.1, 2)),
    ):
        measured = float(np.median([measure() for _ in range(repeats)]))
        rows.append([what, configured, measured, measured / configured])
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="measuring time per repeat (s)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per row; the best is shown")
    parser.add_argument("--echo", default=None, help=argparse.SUPPRESS)  # internal: run the floor server
    args = parser.parse_args(argv)
    if args.echo is not None:
        asyncio.run(_echo_server(bytes.fromhex(args.echo)))
        return
    cell = load_cell()
    server, port = _spawn(["-m", "pathcorr.cli", "serve", "--port", "0", "--seed", "0"])
    echoes = []
    try:
        with Client(TcpLink("127.0.0.1", port)) as c:
            t0 = time.perf_counter()
            measurement_robot(c, cell, "WO-BENCH")
            setup = time.perf_counter() - t0
        hello = encode(m.Hello("bench"), 0)
        workloads = {"STATUS_REQUEST": m.StatusRequest()}
        program = cell.applications[0]
        corrections = m.CorrectionsRequest(program.robot, program.name, "", 1, "")
        with Client(TcpLink("127.0.0.1", port)) as c:
            c.hello("bench")
            replies = {"STATUS_REQUEST": encode(c.status(), 1)}
            try:
                replies["CORRECTIONS_REQUEST 1 point"] = encode(c.request(corrections), 1)
                workloads["CORRECTIONS_REQUEST 1 point"] = corrections
            except RequestFailed as exc:
                print(f"(CORRECTIONS_REQUEST not measured: {exc})")
        rows, ratios, target = [], [], []
        for name, msg in workloads.items():
            frames = [encode(msg, seq) for seq in range(1, 4097)]
            echo, echo_port = _spawn(["-m", "benchmarks.interface", "--echo", replies[name].hex()])
            echoes.append(echo)
            for robots in (1, 4):
                a = _best(port, hello, frames, robots, args.seconds, f"pathcorr {name}, {robots} robot(s)",
                          args.repeats)
                b = _best(echo_port, hello, frames, robots, args.seconds,
                          f"floor: asyncio echo, same sizes, {robots} robot(s)", args.repeats)
                rows += [a, b]
                ratios.append(f"{name}, {robots} robot(s): {a[1] / b[1]:.2f} of the floor's round trips/s, "
                              f"p99 {a[3] / b[3]:.1f}x")
                if robots == 1:
                    target.append(f"{name}: {a[1]:,.0f}/s (>= 5,000: {'yes' if a[1] >= 5000 else 'NO'}), "
                                  f"p99 {a[3] / 1e3:.2f} ms (<= 2 ms: {'yes' if a[3] <= 2000 else 'NO'})")
        rows.append(_row("reference client (blocking), STATUS_REQUEST, 1 robot",
                         _reference_client(port, args.seconds), args.seconds))
        timers = _timers(port, args.repeats)
    finally:
        for proc in (server, *echoes):
            proc.terminate()
            proc.wait(10)
    print(f"robot interface on loopback TCP, server in its own process, best of {args.repeats} x "
          f"{args.seconds:.1f} s per row; "
          f"training + measurement run of {len(cell.measurement.points)} points through it: {setup:.2f} s")
    print(table(["what", "round trips/s", "p50 [us]", "p99 [us]"], rows))
    print("ratio pathcorr / floor: " + "; ".join(ratios))
    print("target, one robot: " + "; ".join(target))
    print(f"timers (median of {args.repeats}):")
    print(table(["timer", "configured [s]", "measured [s]", "measured / configured"], timers))


if __name__ == "__main__":
    main()
