"""``vntsmc reproduce``: the paper's four controllers on its 2-DOF arm, with a report."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/reproduce", help="output directory")
    p.add_argument("--horizon", type=float, default=6.0, help="simulated seconds (default 6)")
    p.add_argument("--gains", action="append", default=[], metavar="FILE",
                   help="also simulate gains from a JSON file (e.g. tuned_gains.json), constant "
                        "or scheduled; repeatable")
    p.add_argument("--no-variants", action="store_true",
                   help="skip the SPEC-option and ς variants section")


def check_horizon(horizon: float, sampling_period: float) -> None:
    """Refuse a horizon that is not a finite number of seconds > 0, or that holds fewer than
    the two samples the report's metrics need (``ValueError`` naming ``--horizon``)."""
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"--horizon must be a finite number > 0, got {horizon:g}")
    if round(horizon / sampling_period) < 2:
        raise ValueError(f"--horizon must be at least {2 * sampling_period:g} s (two samples "
                         f"of {sampling_period * 1e3:g} ms), got {horizon:g}")


def run(args) -> int:
    from vntsmc_jax import load_gains, paper

    from .jobs.reproduce import run_reproduction

    check_horizon(args.horizon, paper.SAMPLING_PERIOD)
    extra = {}
    for path in args.gains:
        name = Path(path).stem.upper()
        extra[name if name not in extra else f"{name}{len(extra)}"] = load_gains(path, n=2)
    t0 = time.perf_counter()
    print(f"vntsmc reproduce: {args.horizon:g} s, output in {args.out}")
    rep = run_reproduction(args.out, args.horizon, extra_gains=extra,
                           variants=not args.no_variants)
    print()
    print("claim".ljust(60), "holds")
    for c in rep["claims"]:
        print(c["key"].ljust(60), "yes" if c["holds"] else "NO")
    print(f"done in {time.perf_counter() - t0:.1f} s; see {Path(args.out) / 'report.md'}")
    return 0
