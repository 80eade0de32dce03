"""How well each gradient option points downhill: cosines with the zeroth-order estimate.

The exact pathwise gradient of the arm's training loss is nearly orthogonal to the slope
of the loss smoothed over a σ-ball (``vntsmc tune-compare`` diagnostics: cosine 0.03 at
the widened start of a 16-knot schedule), so a method that follows it follows noise.  This
script measures, at the start every method of ``vntsmc tune`` starts from (the paper gains
with ς widened, ``tuning.run.widen``; a schedule at zero weights), for each gradient option
of the training loss (``GradientOptions``: exact; surrogate backward passes of widths ``w``
with and without the saturation's; truncated backpropagation windows; the surrogate
gradient of the objective's failure step, ``failure_width``):

* the cosine of each estimator of :mod:`tuning.estimators` (the single-point pathwise
  gradient, its average over ``--pairs`` antithetic pairs at scale ``--sigma``, the
  α-order and inverse-variance blends) with a zeroth-order (antithetic Gaussian-smoothing)
  reference of ``--reference-pairs`` other pairs, which uses losses only and so sees the
  exact objective (:func:`tuning.compare.gradient_diagnostics`, the diagnostics of
  ``vntsmc tune-compare``; every option has the same forward pass and the same seed, so
  the reference is the same for all);
* the **noise ceiling**: the cosine of the zeroth-order estimate of the ``--pairs`` pairs
  with the reference; no estimator can be judged beyond it;
* the cost of the option's gradient call on ``2·pairs + 1`` points (median of
  ``--repeats`` after one untimed call) over the forward-only call on them, and its
  compile seconds.

    python benchmarks/gradient_quality.py [--knots 0,16] [--widths 0.3,1,3]
        [--truncate 200] [--failure-widths 1] [--pairs 8] [--reference-pairs 64]
        [--sigma 0.3] [--train 16]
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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's packages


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
    from gradient_modes import call_seconds

    fn()  # the first call (transfers, allocation) is not timed
    return float(np.median(call_seconds(fn, repeats)))


def measure(knots, opts, start, *, train, pairs, reference_pairs, sigma, repeats, seed,
            say) -> list[dict]:
    import numpy as np
    from gradient_modes import tuning_job

    from tuning.compare import gradient_diagnostics
    from tuning.parameterization import to_raw

    rows = []
    for label, fields in opts:
        job = tuning_job(knots, fields, train)
        ev = job["evaluator"]
        theta = ev.flatten(to_raw(job["par"], start))  # a schedule: zero weights
        k = 2 * pairs + 1
        compile_s = ev.compile(k, True)
        d = gradient_diagnostics(ev, theta, sigma=sigma, pairs=pairs,
                                 reference_pairs=reference_pairs, seed=seed)
        pts = np.repeat(theta[None], k, axis=0)
        grad_s = _median_seconds(lambda p=pts: ev.value_and_grad(p), repeats)
        fwd_s = _median_seconds(lambda p=pts: ev.losses(p), repeats)
        row = {"params": int(ev.dim), "knots": knots, "option": label, "fields": fields,
               "vs_reference": d["vs_reference"],
               "reference_halves": d.get("reference_halves"), "loss": d["loss"],
               "compile_seconds": compile_s, "gradient_seconds": grad_s,
               "forward_seconds": fwd_s, "grad_over_forward": grad_s / fwd_s}
        c = d["vs_reference"]
        say(f"  {label:>34}: pathwise {c['pathwise']:+.3f}, averaged {c['first_order']:+.3f},"
            f" alpha {c['alpha']:+.3f}, ivw {c['ivw']:+.3f} (ceiling {c['zeroth']:+.3f}); "
            f"{row['grad_over_forward']:.1f} x forward (compile {compile_s:.0f} s)")
        rows.append(row)
    return rows


def markdown(summary: dict) -> str:
    a = summary["args"]
    L = [f"# Gradient quality at the widened start (`{summary['command']}`)", "",
         f"Cosines with a zeroth-order reference of {a['reference_pairs']} antithetic pairs "
         f"(σ = {a['sigma']} in the log-gain coordinates; 1: the same direction, 0: "
         f"orthogonal) of each estimator from {a['pairs']} other pairs "
         f"(`tuning.compare.gradient_diagnostics`); the zeroth-order estimate of those "
         f"{a['pairs']} pairs is the noise ceiling. {a['train']} training realizations; "
         f"{summary['machine']}.", "",
         "| params | option | loss | pathwise | averaged first-order | α-order | ivw | "
         "zeroth-order (ceiling) | gradient / forward | compile [s] |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in summary["rows"]:
        c = r["vs_reference"]
        L.append(f"| {r['params']} | {r['option']} | {r['loss']:.4g} | {c['pathwise']:+.3f} | "
                 f"{c['first_order']:+.3f} | {c['alpha']:+.3f} | {c['ivw']:+.3f} | "
                 f"{c['zeroth']:+.3f} | {r['grad_over_forward']:.1f} | "
                 f"{r['compile_seconds']:.0f} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--knots", default="0,16", help="comma-separated; 0: the constant gains")
    p.add_argument("--widths", default="0.3,1,3", help="surrogate widths (empty: none)")
    p.add_argument("--truncate", default="200", help="truncation windows in samples")
    p.add_argument("--failure-widths", default="1",
                   help="widths of the failure step's surrogate gradient (empty: none)")
    p.add_argument("--pairs", type=int, default=8, help="antithetic pairs of the estimators")
    p.add_argument("--reference-pairs", type=int, default=64,
                   help="antithetic pairs of the zeroth-order reference (losses only)")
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
            or a.pairs < 2 or a.reference_pairs < 2 or a.sigma <= 0 or a.train < 1
            or a.repeats < 1):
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
        rows += measure(k, opts, start, train=a.train, pairs=a.pairs,
                        reference_pairs=a.reference_pairs, sigma=a.sigma, repeats=a.repeats,
                        seed=a.seed, say=say)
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
