"""The client of the side-by-side bench: the official ``openpi-client``
(``WebsocketClientPolicy``) sends the same observation to several servers, interleaved.

Standalone: it runs in the reference virtual environment and imports nothing of this project.
Usage::

    python openpi_ref_driver.py PLAN.json

``PLAN.json``: ``{"servers": {name: url}, "observations": {name: msgpack file},
"requests": N, "rounds": R, "warmup": W}``. Each observation file holds one msgpack-numpy
frame (the project's codec writes it; openpi's unpacks it). For each observation and round
every server gets ``W`` warm-up requests, then ``N`` requests each, interleaved one by one
(the order rotates every request, so no server is always first after the client's pause).
Per request the figure is the client's wall time minus the server's reported ``infer_ms``.
Prints one JSON object: ``{obs: [{server: {"overhead_ms": [...], "answered": n}} per
round]}``.
"""
import json
import sys
import time

from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy


def _one(client: WebsocketClientPolicy, obs: dict) -> float | None:
    """Wall time minus the server's ``infer_ms`` (ms), or None without actions."""
    t0 = time.perf_counter()
    reply = client.infer(obs)
    wall = (time.perf_counter() - t0) * 1e3
    if "actions" not in reply:
        return None
    return wall - float(reply["server_timing"]["infer_ms"])


def main(plan: dict) -> dict:
    names = list(plan["servers"])
    out: dict = {}
    for obs_name, path in plan["observations"].items():
        with open(path, "rb") as f:
            obs = msgpack_numpy.unpackb(f.read())
        clients = {n: WebsocketClientPolicy(plan["servers"][n]) for n in names}
        rounds = []
        try:
            for _ in range(int(plan["rounds"])):
                for n in names:
                    for _ in range(int(plan["warmup"])):
                        _one(clients[n], obs)
                got: dict = {n: {"overhead_ms": [], "answered": 0} for n in names}
                for i in range(int(plan["requests"])):
                    for k in range(len(names)):
                        n = names[(i + k) % len(names)]
                        value = _one(clients[n], obs)
                        if value is not None:
                            got[n]["overhead_ms"].append(value)
                            got[n]["answered"] += 1
                rounds.append(got)
        finally:
            for c in clients.values():
                c._ws.close()
        out[obs_name] = rounds
    return out


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        result = main(json.load(f))
    print(json.dumps(result))
