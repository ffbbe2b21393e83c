"""The reference server of the side-by-side bench: an openpi-protocol server shaped like
openpi's ``WebsocketPolicyServer`` and nothing more, with a policy that answers at once.

Standalone: it runs in the reference virtual environment (``openpi-client`` and its pins,
numpy < 2), never in the project's, and imports nothing of this project. Usage::

    python openpi_ref_server.py '{"T": 50, "D": 7}'

prints ``reference serving on ws://127.0.0.1:PORT`` once it listens. The shape: asyncio
``websockets.serve(..., compression=None, max_size=None)``, openpi-client's ``msgpack_numpy``,
the metadata first, then per request recv -> unpack -> infer -> ``server_timing.infer_ms`` ->
pack -> send, all on the event loop.
"""
import asyncio
import json
import sys
import time

import numpy as np
import websockets
import websockets.asyncio.server
from openpi_client import msgpack_numpy


class InstantPolicy:
    """Zeros of the served layout, at once: the serving path alone."""

    def __init__(self, t: int, d: int) -> None:
        self.shape = (t, d)

    def infer(self, obs: dict) -> dict:
        return {"actions": np.zeros(self.shape, np.float32)}


async def main(layout: dict) -> None:
    policy = InstantPolicy(int(layout["T"]), int(layout["D"]))
    metadata = {"variant": "openpi-reference", "action_spec": layout}

    async def handler(ws) -> None:
        packer = msgpack_numpy.Packer()
        await ws.send(packer.pack(metadata))
        prev_total = None
        while True:
            try:
                start = time.monotonic()
                obs = msgpack_numpy.unpackb(await ws.recv())
                t0 = time.monotonic()
                action = policy.infer(obs)
                action["server_timing"] = {"infer_ms": (time.monotonic() - t0) * 1e3}
                if prev_total is not None:
                    action["server_timing"]["prev_total_ms"] = prev_total * 1e3
                await ws.send(packer.pack(action))
                prev_total = time.monotonic() - start
            except websockets.ConnectionClosed:
                return

    async with websockets.asyncio.server.serve(handler, "127.0.0.1", 0, compression=None,
                                               max_size=None) as server:
        port = server.sockets[0].getsockname()[1]
        print(f"reference serving on ws://127.0.0.1:{port}", flush=True)
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main(json.loads(sys.argv[1])))
