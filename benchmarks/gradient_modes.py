"""Forward against reverse mode for the training gradient: compile and per-call seconds.

For each parameterization (``--knots 0,16``: 0 the constant gains, K a time schedule on K
knots of every schedulable gain) and each ``GradientOptions.mode`` (reverse, forward), the
``vntsmc tune`` job's evaluator (``tuning.run.setup``: the arm, ``--train`` realizations,
the default 2 s training horizon) compiles the one-candidate gradient call
(``evaluator.compile(1, True)``, the shape of the pathwise and guided methods' gradient
queries) and times ``--repeats`` calls at the start every method of ``vntsmc tune`` starts
from (the paper gains with ς widened, ``tuning.run.widen``; a schedule at zero weights: the
paper gains' own loop chatters and its gradient overflows); the forward-only call (``K = 1``)
is timed as well, for the gradient-over-forward ratio that ``tuning.driver.GRAD_COST``
stands for.  JAX's persistent compilation cache is off, so compile times are real.

    python benchmarks/gradient_modes.py [--knots 0,16] [--train 16] [--repeats 5]
        [--out results/gradient_modes]

Writes ``OUT/gradient_modes.json``: one row per (parameterization, mode) with ``params``,
``compile_seconds``, ``call_seconds`` (median), ``calls`` (all), ``forward_seconds`` and
``grad_over_forward``, the largest gradient difference between the modes per
parameterization (relative to the largest reverse-mode component), and
``forward_max_params``: the largest parameter count measured at which forward mode was
cheaper per call (0: at none), what ``tuning.problem.FORWARD_MAX_PARAMS`` is set from.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's packages


def tuning_job(knots: int, gradient: dict, train: int):
    """``tuning.run.setup``'s job for the arm's AVNTSMC with the ``gradient`` options
    (``GradientOptions`` fields): constant gains (``knots = 0``) or every schedulable gain
    on ``knots`` time knots, ``train`` training realizations, one of each other set."""
    from tuning.run import setup

    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "gradient.json"
        cfg.write_text(json.dumps({"gradient": gradient}))
        schedule = None if knots == 0 else {"knots": knots, "variable": "time", "fields": None}
        return setup(config=str(cfg), train=train, validate=1, test=1, stress=1,
                     schedule=schedule)


def call_seconds(fn, repeats: int) -> list[float]:
    """Seconds of ``repeats`` calls of ``fn``, one after the other."""
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def widened_start(train: int):
    """The constant gains every method of ``vntsmc tune`` starts from (ς widened)."""
    from tuning.run import widen

    job = tuning_job(0, {"mode": "reverse"}, train)
    with tempfile.TemporaryDirectory() as tmp:
        theta0, _, _ = widen(job, out=Path(tmp), resume=False)
    return job["evaluator"].gains(theta0)


def measure(knots: int, mode: str, train: int, repeats: int, start) -> tuple[dict, object]:
    import numpy as np

    from tuning.parameterization import to_raw

    job = tuning_job(knots, {"mode": mode}, train)
    ev = job["evaluator"]
    theta = ev.flatten(to_raw(job["par"], start))[None]  # a schedule: zero weights
    compile_s = ev.compile(1, True)
    ev.compile(1, False)
    ev.value_and_grad(theta)  # the first call (transfers, allocation) is not timed
    calls = call_seconds(lambda: ev.value_and_grad(theta), repeats)
    ev.losses(theta)
    fwd = call_seconds(lambda: ev.losses(theta), repeats)
    _, g = ev.value_and_grad(theta)
    row = {"form": "constant" if knots == 0 else f"schedule {knots} knots", "knots": knots,
           "mode": mode, "params": int(ev.dim), "compile_seconds": compile_s,
           "call_seconds": float(np.median(calls)), "calls": calls,
           "forward_seconds": float(np.median(fwd)),
           "grad_over_forward": float(np.median(calls) / np.median(fwd))}
    return row, g[0]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--knots", default="0,16", help="comma-separated; 0: the constant gains")
    p.add_argument("--train", type=int, default=16)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default="results/gradient_modes")
    a = p.parse_args(argv)
    knots = [int(x) for x in a.knots.split(",") if x.strip()]
    if any(k < 0 for k in knots) or a.train < 1 or a.repeats < 1:
        p.error("--knots must be >= 0, --train and --repeats >= 1")

    from vntsmc_cli._jax_setup import configure_jax

    configure_jax(compilation_cache=False)
    import jax
    import numpy as np

    rows, agreement = [], {}
    start = widened_start(a.train)
    for k in knots:
        grads = {}
        for mode in ("reverse", "forward"):
            row, grads[mode] = measure(k, mode, a.train, a.repeats, start)
            rows.append(row)
            print(f"{row['form']:>22} ({row['params']:4d} params) {mode:>7}: compile "
                  f"{row['compile_seconds']:6.1f} s, call {row['call_seconds']:.3f} s "
                  f"({row['grad_over_forward']:.1f} x forward)", flush=True)
        scale = max(float(np.max(np.abs(grads["reverse"]))), 1e-300)
        agreement[str(k)] = float(np.max(np.abs(grads["forward"] - grads["reverse"])) / scale)
    cheaper = sorted({r["params"] for r in rows if r["mode"] == "forward" and r["call_seconds"]
                      < next(x["call_seconds"] for x in rows if x["mode"] == "reverse"
                             and x["params"] == r["params"])})
    sizes = sorted({r["params"] for r in rows})
    limit = 0
    for d in sizes:  # the prefix of the sizes where forward mode was cheaper
        if d not in cheaper:
            break
        limit = d
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    args = sys.argv[1:] if argv is None else list(argv)
    summary = {"command": " ".join(["python benchmarks/gradient_modes.py", *args]),
               "train": a.train, "repeats": a.repeats, "rows": rows,
               "max_relative_difference": agreement, "forward_max_params": limit,
               "cpus": os.cpu_count(), "platform": platform.platform(),
               "jax": jax.__version__, "backend": jax.default_backend()}
    (out / "gradient_modes.json").write_text(json.dumps(summary, indent=1))
    print(f"forward mode cheaper per call up to {limit} parameters; wrote "
          f"{out}/gradient_modes.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
