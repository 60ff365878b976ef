"""CPU of an idle ``hydromodal serve`` with one panel stream open, over time (issue 24,
Low: "serve CPU creeps 11 -> 18 % over 3 min").

Starts ``hydromodal serve`` on a free loopback port, opens one WebSocket stream as the
panel does (its own Host and Origin, every frame acknowledged), and prints the server
process's CPU share (user + system time from ``/proc/<pid>/stat`` over each interval,
in % of one core) every ``--every`` seconds for ``--minutes``.  A creep shows as a rising
column; the fixed server stays flat after the FIFO and the timing ring have filled.

    python benchmarks/bench_serve_idle.py --minutes 3 --every 15

Linux only (``/proc``); needs the ``websockets`` package (a dependency of the panel's
uvicorn[standard]).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid``."""
    with open(f"/proc/{pid}/stat") as fh:
        parts = fh.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, pid: int, minutes: float, every: float) -> None:
    import websockets

    host = f"127.0.0.1:{port}"
    url = f"ws://{host}/ws?client=bench-idle"
    async with websockets.connect(url, origin=f"http://{host}", max_size=2**24) as ws:
        frames = 0

        async def reader():
            nonlocal frames
            async for raw in ws:
                frames += 1
                n = json.loads(raw).get("n", 0)
                await ws.send(json.dumps({"ack": n}))

        task = asyncio.create_task(reader())
        t0 = time.monotonic()
        c_prev, t_prev, f_prev = cpu_s(pid), t0, 0
        print(f"{'t [s]':>6} {'CPU [%]':>8} {'frames/s':>9}", flush=True)
        while time.monotonic() - t0 < minutes * 60:
            await asyncio.sleep(every)
            c, t = cpu_s(pid), time.monotonic()
            print(f"{t - t0:6.0f} {100 * (c - c_prev) / (t - t_prev):8.1f} "
                  f"{(frames - f_prev) / (t - t_prev):9.1f}", flush=True)
            c_prev, t_prev, f_prev = c, t, frames
        task.cancel()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--every", type=float, default=15.0)
    a = ap.parse_args()
    port = free_port()
    runs = f"/tmp/bench-serve-idle-{os.getpid()}"
    srv = subprocess.Popen([sys.executable, "-m", "hydromodal.cli", "serve", "--port",
                            str(port), "--runs-dir", runs], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:  # until the server accepts connections
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.2)
        time.sleep(2.0)  # the compiled loop warms up
        asyncio.run(watch(port, srv.pid, a.minutes, a.every))
    finally:
        srv.terminate()
        srv.wait(timeout=30)


if __name__ == "__main__":
    main()
