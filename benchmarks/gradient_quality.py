"""How well each gradient option points downhill: cosines with the zeroth-order estimate.

The exact pathwise gradient of the arm's training loss is nearly orthogonal to the slope
of the loss smoothed over a σ-ball (``vntsmc tune-compare`` diagnostics: cosine 0.03 at
the widened start of a 16-knot schedule), so a method that follows it follows noise.  This
script measures, at the start every method of ``vntsmc tune`` starts from (the paper gains
with ς widened, ``tuning.run.widen``; a schedule at zero weights), for each gradient option
of the training loss (``GradientOptions``: exact; surrogate backward passes of widths ``w``
with and without the saturation's; truncated backpropagation windows; the surrogate
gradient of the objective's failure step, ``failure_width``):

* ``pathwise_vs_zeroth``: the cosine of the single-point gradient with a zeroth-order
  (antithetic Gaussian-smoothing) estimate of ``--pairs`` pairs at scale ``--sigma``, which
  uses losses only and so sees the exact objective (every option has the same forward pass,
  so one zeroth-order estimate serves them all);
* ``first_order_vs_zeroth``: the same for the option's gradient averaged over the
  perturbed points (``tuning.estimators.first_order_mean``);
* the **noise ceiling** ``zeroth_halves``: the cosine between the zeroth-order estimates
  of the two halves of the pairs.  An option cannot be judged beyond it: with few pairs two
  zeroth-order estimates of one slope disagree too;
* the cost of the option's gradient call on those ``2·pairs + 1`` points (median of
  ``--repeats`` after one untimed call) over the forward-only call on them, and its
  compile seconds.

    python benchmarks/gradient_quality.py [--knots 0,16] [--widths 0.3,1,3]
        [--truncate 200] [--failure-widths 1] [--pairs 16] [--sigma 0.3] [--train 16]
        [--out results/gradient_quality]

Writes ``OUT/gradient_quality.json`` and ``OUT/gradient_quality.md`` (one row per
parameterization and option).  JAX's persistent compilation cache is on (the ``vntsmc``
command's), so a rerun compiles from it; compile seconds are reported, never mixed into
call seconds.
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


def _job(knots: int, gradient: dict, train: int):
    from tuning.run import setup

    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "gradient.json"
        cfg.write_text(json.dumps({"gradient": gradient}))
        schedule = None if knots == 0 else {"knots": knots, "variable": "time", "fields": None}
        return setup(config=str(cfg), train=train, validate=1, test=1, stress=1,
                     schedule=schedule)


def options(widths, truncate, failure_widths=()) -> list[tuple[str, dict]]:
    """The gradient options compared: ``(label, GradientOptions fields)``."""
    out = [("exact", {})]
    out += [(f"surrogate w={w:g}", {"surrogate_width": w}) for w in widths]
    if widths:
        w = widths[len(widths) // 2]
        out.append((f"surrogate w={w:g} + saturation",
                     {"surrogate_width": w, "saturation": "surrogate"}))
    out += [(f"truncated {t} samples", {"truncate": t}) for t in truncate]
    out += [(f"failure f={f:g}", {"failure_width": f}) for f in failure_widths]
    if widths and failure_widths:
        w, f = widths[len(widths) // 2], failure_widths[len(failure_widths) // 2]
        out.append((f"failure f={f:g} + surrogate w={w:g}",
                     {"failure_width": f, "surrogate_width": w}))
    return out


def _median_seconds(fn, repeats: int) -> float:
    import numpy as np

    fn()  # the first call (transfers, allocation) is not timed
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return float(np.median(out))


def measure(knots, opts, start, *, train, pairs, sigma, repeats, seed, say) -> list[dict]:
    import numpy as np

    from tuning.estimators import cosine, first_order_mean, zeroth_order
    from tuning.parameterization import to_raw

    rng = np.random.default_rng(seed)
    rows, zo = [], None
    for label, fields in opts:
        job = _job(knots, fields, train)
        ev = job["evaluator"]
        theta = ev.flatten(to_raw(job["par"], start))  # a schedule: zero weights
        if zo is None:  # one zeroth-order estimate for every option: same forward pass
            eps = rng.standard_normal((pairs, ev.dim))
            pts = np.vstack([theta[None], theta + sigma * eps, theta - sigma * eps])
            ev.compile(len(pts), False)
            f = ev.losses(pts)
            fp, fm = f[1:pairs + 1], f[pairs + 1:]
            est = zeroth_order(fp, fm, eps, sigma)
            zo = est[0] if isinstance(est, tuple) else est
            h = pairs // 2
            halves = [zeroth_order(fp[s], fm[s], eps[s], sigma)
                      for s in (slice(0, h), slice(h, pairs))]
            halves = [x[0] if isinstance(x, tuple) else x for x in halves]
            ceiling = cosine(*halves)
            say(f"{ev.dim} parameters: loss at the start {f[0]:.4g}, zeroth-order estimate "
                f"of {pairs} pairs, its halves' cosine {ceiling:.3f}")
        compile_s = ev.compile(len(pts), True)
        _, g = ev.value_and_grad(pts)
        g0 = g[0]
        fo = first_order_mean(g[1:])
        fo = fo[0] if isinstance(fo, tuple) else fo
        grad_s = _median_seconds(lambda: ev.value_and_grad(pts), repeats)
        fwd_s = _median_seconds(lambda: ev.losses(pts), repeats)
        row = {"params": int(ev.dim), "knots": knots, "option": label, "fields": fields,
               "pathwise_vs_zeroth": cosine(g0, zo), "first_order_vs_zeroth": cosine(fo, zo),
               "zeroth_halves": ceiling, "gradient_norm": float(np.linalg.norm(g0)),
               "finite_gradients": int(np.all(np.isfinite(g), axis=1).sum()),
               "points": int(len(pts)), "compile_seconds": compile_s,
               "gradient_seconds": grad_s, "forward_seconds": fwd_s,
               "grad_over_forward": grad_s / fwd_s}
        say(f"  {label:>32}: pathwise {row['pathwise_vs_zeroth']:+.3f}, averaged "
            f"{row['first_order_vs_zeroth']:+.3f}, {row['grad_over_forward']:.1f} x forward "
            f"(compile {compile_s:.0f} s)")
        rows.append(row)
    return rows


def markdown(summary: dict) -> str:
    a = summary["args"]
    L = [f"# Gradient quality at the widened start (`{summary['command']}`)", "",
         f"Cosines with the zeroth-order estimate ({a['pairs']} antithetic pairs, σ = "
         f"{a['sigma']} in the log-gain coordinates; 1: the same direction, 0: "
         f"orthogonal); {a['train']} training realizations; {summary['machine']}.", "",
         "| params | option | pathwise vs zeroth | averaged vs zeroth | zeroth halves "
         "(ceiling) | gradient / forward | compile [s] |", "|---|---|---|---|---|---|---|"]
    for r in summary["rows"]:
        L.append(f"| {r['params']} | {r['option']} | {r['pathwise_vs_zeroth']:+.3f} | "
                 f"{r['first_order_vs_zeroth']:+.3f} | {r['zeroth_halves']:+.3f} | "
                 f"{r['grad_over_forward']:.1f} | {r['compile_seconds']:.0f} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--knots", default="0,16", help="comma-separated; 0: the constant gains")
    p.add_argument("--widths", default="0.3,1,3", help="surrogate widths (empty: none)")
    p.add_argument("--truncate", default="200", help="truncation windows in samples")
    p.add_argument("--failure-widths", default="1",
                   help="widths of the failure step's surrogate gradient (empty: none)")
    p.add_argument("--pairs", type=int, default=16)
    p.add_argument("--sigma", type=float, default=0.3)
    p.add_argument("--train", type=int, default=16)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/gradient_quality")
    a = p.parse_args(argv)
    knots = [int(x) for x in a.knots.split(",") if x.strip()]
    widths = [float(x) for x in a.widths.split(",") if x.strip()]
    truncate = [int(x) for x in a.truncate.split(",") if x.strip()]
    failure = [float(x) for x in a.failure_widths.split(",") if x.strip()]
    if (any(k < 0 for k in knots) or any(w <= 0 for w in widths)
            or any(t < 1 for t in truncate) or any(f <= 0 for f in failure)
            or a.pairs < 2 or a.sigma <= 0 or a.train < 1 or a.repeats < 1):
        p.error("need --knots >= 0, --widths and --failure-widths > 0, --truncate >= 1, "
                "--pairs >= 2, "
                "--sigma > 0, --train and --repeats >= 1")

    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()
    import jax

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from gradient_modes import widened_start

    def say(msg):
        print(msg, flush=True)

    start = widened_start(a.train)
    opts = options(widths, truncate, failure)
    rows = []
    for k in knots:
        rows += measure(k, opts, start, train=a.train, pairs=a.pairs, sigma=a.sigma,
                        repeats=a.repeats, seed=a.seed, say=say)
    args = sys.argv[1:] if argv is None else list(argv)
    summary = {"command": " ".join(["python benchmarks/gradient_quality.py", *args]),
               "args": vars(a), "rows": rows,
               "machine": f"{os.cpu_count()} CPUs, {platform.platform()}",
               "jax": jax.__version__, "backend": jax.default_backend()}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gradient_quality.json").write_text(json.dumps(summary, indent=1))
    (out / "gradient_quality.md").write_text(markdown(summary))
    print(markdown(summary))
    print(f"wrote {out}/gradient_quality.json and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
