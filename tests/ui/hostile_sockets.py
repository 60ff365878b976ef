"""Hold N hostile connections open against a panel on 127.0.0.1 (issue 24, item 1).

``python -m tests.ui.hostile_sockets PORT N HOLD_S``: a third complete a WebSocket
handshake with the panel's own Host and Origin (the worst case: they pass the origin
policy) and never read a frame; a third connect and send nothing; a third send half a
request and stall.  Prints ``open <n>`` once every socket is connected, holds them
``HOLD_S`` seconds (loopback only, bounded in count and time) and exits.
"""

from __future__ import annotations

import asyncio
import base64
import os
import sys
import time


async def _one(port: int, k: int, keep: list) -> None:
    try:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
    except OSError:
        return
    keep.append(writer)
    host = f"127.0.0.1:{port}"
    if k % 3 == 0:
        key = base64.b64encode(os.urandom(16)).decode()
        writer.write((f"GET /ws?client=hostile{k} HTTP/1.1\r\nHost: {host}\r\n"
                      f"Origin: http://{host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                      f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                     .encode())
    elif k % 3 == 1:
        writer.write(f"POST /api/command HTTP/1.1\r\nHost: {host}\r\n".encode())  # stalls
    # the rest connect and say nothing
    try:
        await writer.drain()
    except OSError:
        pass


async def main(port: int, n: int, hold_s: float) -> None:
    keep: list = []
    await asyncio.gather(*(_one(port, k, keep) for k in range(n)))
    print(f"open {len(keep)}", flush=True)
    t_end = time.monotonic() + hold_s
    while time.monotonic() < t_end:
        await asyncio.sleep(0.1)
    for w in keep:
        w.close()


if __name__ == "__main__":
    port, n, hold = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    if n > 2000 or hold > 120:
        raise SystemExit("bounded: at most 2000 sockets for at most 120 s")
    asyncio.run(main(port, n, hold))
