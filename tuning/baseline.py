"""Gradient-free baselines over the same parameterization and objective.

:func:`continuation` is a 1-D geometric search on the boundary layer ς (all joints
scaled together), forward simulations only.  The tuner uses it once before Adam:
with the paper's ς = 0.001 the sampled loop chatters and its gradient overflows
(measured: |∂ℓ/∂θ| ~ 1e37 after 0.1 s, non-finite beyond), so gradients are only
taken once the loop is in the smooth regime.

:func:`random_search` is the baseline of the report: rounds of Gaussian steps in θ
around the best point so far, scored together in one batched call, the best accepted
when it improves the training objective, for a wall-clock budget; the best point is
then scored on the validation set.
"""

from __future__ import annotations

import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from .parameterization import to_gains

__all__ = ["continuation", "random_search"]


def continuation(problem, raw: dict, *, factor: float = 3.0, probes: int = 6,
                 progress: bool = True) -> tuple[dict, list]:
    """Scale ς by ``factor**k`` (k = 0..probes) and keep the best training objective.

    Returns:
        ``(θ, [(ς multiplier, training objective), ...])``; θ is unchanged when ς is not free.
    """
    if "varsigma" not in raw:
        return raw, []
    scores = []
    for k in range(probes + 1):
        cand = dict(raw)
        cand["varsigma"] = raw["varsigma"] + _log_shift(problem, k * math.log(factor))
        v, _, _ = problem.objective(to_gains(problem.par, cand), problem.train, "train")
        scores.append((factor**k, v))
        if progress:
            print(f"  boundary layer x{factor**k:g}: training objective {v:.4g}", flush=True)
    best = int(np.nanargmin([s for _, s in scores]))
    out = dict(raw)
    out["varsigma"] = raw["varsigma"] + _log_shift(problem, best * math.log(factor))
    return out, scores


def _log_shift(problem, amount: float):
    m = problem.par.maps[problem.par.free.index("varsigma")]
    if m != "log":
        raise ValueError("continuation needs the log map for varsigma")
    return amount


def random_search(problem, raw0: dict, budget_seconds: float, *, sigma: float = 0.3,
                  population: int = 6, seed: int = 0, progress: bool = True) -> dict:
    """(1+λ) random search in θ with a wall-clock budget.

    Each round draws ``population`` Gaussian steps around the best point so far, scores
    them in one batched forward call (:meth:`~tuning.problem.TuningProblem.train_losses`,
    the evaluator the gradient tuner's line search uses) and keeps the best if it improves.

    Args:
        problem: a :class:`~tuning.problem.TuningProblem`.
        raw0: start θ.
        budget_seconds: wall-clock budget (including its compilation).
        sigma: step standard deviation in θ units (log-gain: ~30 % relative).
        population: candidates per round (λ).
        seed: PRNG seed.

    Returns:
        dict with ``raw`` (best θ), ``train`` (its training objective), ``validation``
        (with ``validation_terms`` and the per-realization ``validation_metrics``),
        ``evaluations`` (candidates scored), ``history`` (``wall``, ``train`` of accepted
        points, ``end``: the search's last instant) and ``wall``.
    """
    if population < 1 or not sigma > 0:
        raise ValueError(f"population must be >= 1 and sigma > 0, got {population}, {sigma}")
    t0 = shown = time.time()
    tty = sys.stdout.isatty()  # redraw in place on a terminal; a line every 5 s in a log
    key = jax.random.PRNGKey(seed)
    best, fbest, hist, evals = dict(raw0), math.inf, {"wall": [], "train": []}, 0
    while not hist["wall"] or time.time() - t0 < budget_seconds:
        key, sub = jax.random.split(key)
        ks = jax.random.split(sub, len(best))
        cand = {k: best[k][None] + sigma * jax.random.normal(kk, (population,) + jnp.shape(best[k]))
                for k, kk in zip(best, ks, strict=True)}
        if not hist["wall"]:  # the first round also scores the start (row 0: no step)
            cand = {k: v.at[0].set(best[k]) for k, v in cand.items()}
        fs = np.asarray(problem.train_losses(cand), dtype=float)
        fs = np.where(np.isfinite(fs), fs, np.inf)
        if not hist["wall"]:
            fbest = float(fs[0])
            hist["wall"].append(time.time() - t0)
            hist["train"].append(fbest)
        evals += population
        j = int(np.argmin(fs))
        if fs[j] < fbest:
            best, fbest = {k: v[j] for k, v in cand.items()}, float(fs[j])
            hist["wall"].append(time.time() - t0)
            hist["train"].append(fbest)
        if progress and (tty or time.time() - shown >= 5.0):
            shown = time.time()
            text = (f"  random search: {evals} evaluations, best training objective {fbest:.4g} "
                    f"{shown - t0:.0f}s")
            print("\r" + text if tty else text, end="" if tty else "\n", flush=True)
    if progress and tty:
        print()
    hist["end"] = time.time() - t0
    val, terms, metrics = problem.raw_objective(best)
    return {"raw": best, "train": fbest, "validation": val, "validation_terms": terms,
            "validation_metrics": metrics, "evaluations": evals, "history": hist,
            "wall": time.time() - t0}
