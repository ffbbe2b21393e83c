"""``hermite-vla spectrum --T 10 --K 2 [--json]``: conditioning of the Hermite operator."""
from __future__ import annotations

import argparse
import json
import math

from policy_server.hermite import spectrum
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--T", type=int, required=True, help="chunk length (control steps)")
    parser.add_argument("--K", type=int, required=True, help="number of Hermite segments")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    try:
        s = spectrum(args.T, args.K)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    if args.json:
        d = s.as_dict()
        d["cond"] = "inf" if math.isinf(d["cond"]) else d["cond"]
        print_json(d)
        return 0
    print(f"T={s.T} K={s.K}  H is {s.T} x {4 * s.K}")
    print(f"segment samples : {list(s.segment_samples)} (each needs >= 4)")
    print(f"sigma_min       : {s.sigma_min:.6g}")
    print(f"sigma_max       : {s.sigma_max:.6g}")
    print(f"condition number: {s.cond:.6g}")
    print(f"identifiable    : {'yes' if s.identifiable else 'no (rank deficient)'}")
    return 0
