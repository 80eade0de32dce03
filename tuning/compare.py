"""Statistics of a comparison of tuning methods over seeds (``vntsmc tune-compare``).

The comparison itself (runs, ``compare.json``, ``compare.md``, ``compare.png``) is the job
:mod:`vntsmc_cli.jobs.compare`; this module holds what decides from its runs, so that a
report can be recomputed from ``compare.json`` alone.

**Statistics that decide** (:func:`decide`, recomputed by ``--report``): per method the
median test objective over seeds with a percentile-bootstrap interval
(:func:`bootstrap_median_ci`: ``level`` 0.95, :data:`BOOTSTRAP_RESAMPLES` resamples of the
seeds, NumPy generator seeded with :data:`BOOTSTRAP_SEED`, so a report is reproducible);
the **reference** is the gradient-free entry (``uses_gradient`` false) with the lowest
median test objective, and every other entry is paired with it seed by seed
(:func:`paired_statistics`): wins, ties and losses of the per-seed test objective (a
non-finite one counts as +inf), and the median of the per-seed difference
``method − reference`` with its bootstrap interval (over the seeds where both are
finite).  An interval entirely below 0 (``verdict`` ``better``) says the method beats
the reference on these seeds beyond resampling noise, one above 0 ``worse``; one that
contains 0 does not decide (``undecided``).  With few seeds the percentile interval of a
median spans the whole sample: with 5 seeds a resampled median equals the smallest value
with probability above 2.5 % (``tests/test_tuning_compare.py::
test_bootstrap_median_ci_against_the_exact_bootstrap`` works it out), so the interval is
the smallest to the largest difference and ``better`` means a win on every seed.
``*_lost`` and ``*_failed`` (failed = diverged or lost tracking) totals are null when a
run lacks them.

``compare.md`` tabulates the same, ``compare.png`` draws the best validation objective
against search time (median and band over seeds, one line per method).
"""

from __future__ import annotations

import math

import numpy as np

from .estimators import alpha_blend, cosine, first_order_mean, ivw_blend, zeroth_order
from .methods import METHODS

__all__ = ["BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "LEVEL",
           "bootstrap_median_ci", "decide", "estimator_of", "gradient_diagnostics", "members",
           "paired_statistics", "portfolio_row", "summarize_runs", "uses_gradient", "verdict"]

#: Bootstrap resamples of the seeds behind every interval of the report.
BOOTSTRAP_RESAMPLES = 10_000
#: Seed of the bootstrap's NumPy generator (the same intervals on every report).
BOOTSTRAP_SEED = 0
LEVEL = 0.95


def _finite(values) -> np.ndarray:
    x = np.array([np.nan if v is None else v for v in values], dtype=float)
    return x[np.isfinite(x)]


def bootstrap_median_ci(values, *, level: float = LEVEL, resamples: int = BOOTSTRAP_RESAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> list[float] | None:
    """Percentile-bootstrap interval ``[lo, hi]`` of the median of the finite ``values``.

    ``resamples`` samples of ``n`` values drawn with replacement (``numpy.random.
    default_rng(seed)``); the interval is the ``(1 − level)/2`` and ``(1 + level)/2``
    quantiles (NumPy's default interpolation) of their medians.  None when no value is
    finite; ``[x, x]`` for a single value.
    """
    if not 0 < level < 1 or resamples < 1:
        raise ValueError(f"need 0 < level < 1 and resamples >= 1, got {level}, {resamples}")
    x = _finite(values)
    if x.size == 0:
        return None
    rng = np.random.default_rng(seed)
    medians = np.median(x[rng.integers(0, x.size, size=(int(resamples), x.size))], axis=1)
    lo, hi = np.quantile(medians, [(1 - level) / 2, (1 + level) / 2])
    return [float(lo), float(hi)]


def _by_seed(runs: list[dict]) -> dict:
    def value(r):
        v = r.get("test_objective")
        return math.inf if v is None or not math.isfinite(v) else float(v)

    return {r["seed"]: value(r) for r in runs}


def paired_statistics(runs: list[dict], reference_runs: list[dict], *, level: float = LEVEL,
                      resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> dict:
    """Seed-by-seed test objectives of ``runs`` against ``reference_runs`` (module docs).

    Returns ``{seeds, wins, ties, losses, median_difference, difference_ci95}``: counts over
    the seeds both have (a non-finite objective counts as +inf: a win is strictly lower),
    the median of ``method − reference`` over the seeds where both are finite and its
    :func:`bootstrap_median_ci` (None when there is none).
    """
    a, b = _by_seed(runs), _by_seed(reference_runs)
    seeds = sorted(set(a) & set(b))
    wins = sum(a[k] < b[k] for k in seeds)
    ties = sum(a[k] == b[k] for k in seeds)
    diff = np.array([a[k] - b[k] for k in seeds if math.isfinite(a[k]) and math.isfinite(b[k])])
    return {"seeds": len(seeds), "wins": int(wins), "ties": int(ties),
            "losses": len(seeds) - int(wins) - int(ties),
            "median_difference": float(np.median(diff)) if diff.size else None,
            "difference_ci95": bootstrap_median_ci(diff, level=level, resamples=resamples,
                                                   seed=seed)}


def decide(methods: dict) -> dict:
    """Add ``vs_reference`` to each summary of ``methods`` (``{name: summary}``, in place).

    The reference is the gradient-free entry with the lowest median test objective (the
    first in order on a tie); it and, without a reference, every entry get None.

    Returns:
        The ``reference`` record of ``compare.json`` (module docs).
    """
    free = [m for m, r in methods.items()
            if not r["uses_gradient"] and r.get("median_test_objective") is not None]
    ref = min(free, key=lambda m: methods[m]["median_test_objective"]) if free else None
    for m, r in methods.items():
        vs = None if ref is None or m == ref else paired_statistics(r["runs"],
                                                                    methods[ref]["runs"])
        r["vs_reference"] = None if vs is None else {**vs, "verdict": verdict(vs)}
    return {"method": ref, "rule": "the gradient-free entry with the lowest median test "
            "objective", "level": LEVEL, "resamples": BOOTSTRAP_RESAMPLES,
            "bootstrap_seed": BOOTSTRAP_SEED}


def estimator_of(name: str) -> str | None:
    """The gradient estimator behind the steps of method ``name`` (its ``Method.estimator``).

    None for a gradient-free method or a name that is not a single method of
    :data:`~tuning.methods.METHODS` (a portfolio, ``auto``).
    """
    return METHODS[name]().estimator if name in METHODS else None


def gradient_diagnostics(ev, theta, *, sigma: float = 0.3, pairs: int = 8,
                         reference_pairs: int = 64, seed: int = 0):
    """How well each gradient estimator points at ``theta`` (two batched calls).

    One batch of ``2·pairs + 1`` points with gradients (``θ`` and antithetic pairs
    ``θ ± σ ε_i``) gives every estimator of :mod:`tuning.estimators` from the same
    samples: the single-point **pathwise** gradient, the **first-order** average over the
    pairs, the **zeroth-order** estimate, the **α-order** blend (:func:`alpha_blend`) and
    the inverse-variance blend (**ivw**, :func:`ivw_blend`).  A second, independent batch
    of ``reference_pairs`` antithetic pairs (losses only) gives a zeroth-order
    **reference** of the smoothed loss's slope.  ``vs_reference`` holds each estimator's
    cosine with it; the zeroth-order entry is the noise ceiling (two unbiased estimates of
    one slope from different samples), which no estimator can be judged beyond, and
    ``reference_halves`` the cosine between the zeroth-order estimates of the reference's
    two halves (how well the reference knows the slope itself).  Cosines
    of estimates that share samples with the reference would be inflated by the sharing,
    which is why the reference has its own.

    The older keys compare within the first batch: ``pathwise_vs_zeroth`` (the
    single-point pathwise gradient against that batch's zeroth-order estimate),
    ``first_order_vs_zeroth`` and ``pathwise_vs_first_order``.  If the averaged first-order
    gradient also disagrees with the zeroth-order one, cliffs bias it; if it agrees, the
    single point only sees the wrong scale.

    When the evaluator's problem trains on surrogate gradients
    (``GradientOptions.surrogate_width > 0``), its pathwise gradients are the surrogate's,
    and two keys say so: ``surrogate_width`` and ``surrogate_vs_zeroth`` (the cosine of
    the single-point surrogate gradient with the zeroth-order estimate, which uses losses
    only and so sees the exact objective).
    """
    rng = np.random.default_rng(seed)
    eps = rng.standard_normal((pairs, ev.dim))
    theta = np.asarray(theta, float)
    pts = np.vstack([theta[None], theta + sigma * eps, theta - sigma * eps])
    f, g = ev.value_and_grad(pts)
    fp, fm = f[1:pairs + 1], f[pairs + 1:]
    gp, gm = g[1:pairs + 1], g[pairs + 1:]
    zo_g = zeroth_order(fp, fm, eps, sigma).mean
    fo_g = first_order_mean(g[1:]).mean
    out = {"sigma": sigma, "pairs": pairs, "loss": float(f[0]),
           "pathwise_vs_zeroth": float(cosine(g[0], zo_g)),
           "first_order_vs_zeroth": float(cosine(fo_g, zo_g)),
           "pathwise_vs_first_order": float(cosine(g[0], fo_g))}
    if reference_pairs:
        ref_eps = np.random.default_rng([seed, 1]).standard_normal((reference_pairs, ev.dim))
        rf = ev.losses(np.vstack([theta + sigma * ref_eps, theta - sigma * ref_eps]))
        rp, rm = rf[:reference_pairs], rf[reference_pairs:]
        ref_g = zeroth_order(rp, rm, ref_eps, sigma).mean
        blends = {"alpha": alpha_blend(fp, fm, gp, gm, eps, sigma).gradient,
                  "ivw": ivw_blend(fp, fm, gp, gm, eps, sigma).gradient}
        est = {"pathwise": g[0], "first_order": fo_g, "zeroth": zo_g, **blends}
        out["reference_pairs"] = reference_pairs
        out["vs_reference"] = {k: (float("nan") if v is None else float(cosine(v, ref_g)))
                               for k, v in est.items()}
        h = reference_pairs // 2
        if h >= 1:  # how well the reference agrees with itself: its two halves
            halves = [zeroth_order(rp[sl], rm[sl], ref_eps[sl], sigma).mean
                      for sl in (slice(0, h), slice(h, reference_pairs))]
            out["reference_halves"] = float(cosine(*halves))
    options = getattr(getattr(ev, "problem", None), "gradient", None)
    width = float(getattr(options, "surrogate_width", 0.0) or 0.0)
    if width > 0:
        out["surrogate_width"] = width
        out["surrogate_vs_zeroth"] = float(cosine(g[0], zo_g))
    return out


def summarize_runs(runs: list[dict], uses_gradient: bool) -> dict:
    """One entry of ``compare.json``'s ``methods`` from its per-seed runs (medians, the
    bootstrap interval of the median test objective, totals; ``vs_reference`` comes from
    :func:`decide`)."""
    def med(k):
        v = [r[k] for r in runs if r.get(k) is not None and math.isfinite(r[k])]
        return float(np.median(v)) if v else None

    tests = [r["test_objective"] for r in runs]
    # Flatness: training objective under σ = 0.05 log-gain perturbations over its value at
    # the method's best point (median over perturbations, then over seeds; worst of all).
    pert = [r["perturbation"] for r in runs if r.get("perturbation")
            and r["perturbation"]["at_point"] > 0]
    flat = {"perturbation_sigma": pert[0]["sigma"] if pert else None,
            "median_perturbation_ratio": (float(np.median([x["median"] / x["at_point"]
                                                           for x in pert])) if pert else None),
            "worst_perturbation_ratio": (float(max(x["worst"] / x["at_point"] for x in pert))
                                         if pert else None)}
    def total(k):  # None when a run lacks the count (written before it existed)
        v = [r.get(k) for r in runs]
        return None if any(x is None for x in v) else int(sum(v))

    return {"uses_gradient": uses_gradient, **flat, "median_test_objective": med("test_objective"),
            "median_test_ci95": bootstrap_median_ci([r.get("test_objective") for r in runs]),
            "test_quartiles": [float(np.percentile(tests, 25)), float(np.percentile(tests, 75))],
            "median_stress_objective": med("stress_objective"),
            "median_validation_objective": med("validation"),
            "test_diverged_total": int(sum(r["test_diverged"] for r in runs)),
            "stress_diverged_total": int(sum(r["stress_diverged"] for r in runs)),
            **{f"{w}_{k}_total": total(f"{w}_{k}") for w in ("test", "stress")
               for k in ("lost", "failed")},
            "median_evaluations_per_second": med("evaluations_per_second"),
            "median_compile_seconds": med("compile_seconds"), "runs": runs}


def members(name: str, auto: tuple) -> tuple:
    """The methods behind a comparison entry: ``auto``, ``a+b`` (a portfolio) or one."""
    if name == "auto":
        return tuple(auto)
    return tuple(x.strip() for x in name.split("+") if x.strip())


def uses_gradient(name: str, auto: tuple) -> bool:
    """Whether any method behind the entry ``name`` uses gradients."""
    return any(METHODS[m]().uses_gradient for m in members(name, auto))


def portfolio_row(rows: dict, results: dict, name: str = "auto") -> tuple[dict, dict]:
    """The row and history of a portfolio of methods run one after the other.

    The row is the member with the lowest validation objective (``chosen``), with the
    members' evaluations, queries and seconds summed; the history is the members'
    histories end to end (search seconds offset) with the best validation so far.
    """
    finite = {k: r for k, r in rows.items() if math.isfinite(r["validation"])}
    pool = finite or rows
    best = min(pool, key=lambda k: pool[k]["validation"])
    row = dict(rows[best], method=name, chosen=best, members=list(rows))
    for k in ("evaluations", "queries", "gradient_evaluations", "compile_seconds",
              "search_seconds", "validation_seconds", "wall_seconds"):
        row[k] = float(sum(r[k] for r in rows.values()))
    row["evaluations_per_second"] = (row["evaluations"] / row["search_seconds"]
                                     if row["search_seconds"] > 0 else None)
    hist: dict = {}
    offset, wall, done, best_val = 0.0, 0.0, 0.0, math.inf
    for member, r in rows.items():
        for k, vals in results[member].history.items():
            if k == "seconds":
                vals = [v + offset for v in vals]
            elif k == "evaluations":
                vals = [v + done for v in vals]
            elif k == "wall":
                vals = [v + wall for v in vals]
            elif k == "best_validation":
                so_far = []
                for x in vals:
                    if x is not None and math.isfinite(x):
                        best_val = min(best_val, x)
                    so_far.append(best_val if math.isfinite(best_val) else x)
                vals = so_far
            hist.setdefault(k, []).extend(vals)
        offset += r["search_seconds"]
        wall += r["wall_seconds"]
        done += r["evaluations"]
    return row, hist


def verdict(vs: dict | None) -> str:
    """``better`` / ``worse``: the difference's interval is below / above 0; else
    ``undecided`` (``-`` without a pairing)."""
    ci = None if vs is None else vs.get("difference_ci95")
    if ci is None:
        return "-"
    return "better" if ci[1] < 0 else "worse" if ci[0] > 0 else "undecided"


