"""Gradient-free baselines over the same parameterization and objective.

:func:`continuation` is a 1-D geometric search on the boundary layer ς (all joints
scaled together), forward simulations only.  The tuner uses it once before Adam:
with the paper's ς = 0.001 the sampled loop chatters and its gradient overflows
(measured: |∂ℓ/∂θ| ~ 1e37 after 0.1 s, non-finite beyond), so gradients are only
taken once the loop is in the smooth regime.

:func:`random_search` is the baseline of the report: Gaussian steps in θ around the
best point so far, accepted when the training objective improves, for a wall-clock
budget; the best point is then scored on the validation set.
"""

from __future__ import annotations

import math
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
                  seed: int = 0, progress: bool = True) -> dict:
    """(1+1) random search in θ with a wall-clock budget.

    Args:
        problem: a :class:`~tuning.problem.TuningProblem`.
        raw0: start θ.
        budget_seconds: wall-clock budget (including its compilation).
        sigma: step standard deviation in θ units (log-gain: ~30 % relative).
        seed: PRNG seed.

    Returns:
        dict with ``raw`` (best θ), ``train`` (its training objective), ``validation``,
        ``evaluations`` and ``history`` (``wall``, ``train`` of accepted points).
    """
    t0 = time.time()
    key = jax.random.PRNGKey(seed)
    best = dict(raw0)
    fbest, _, _ = problem.objective(to_gains(problem.par, best), problem.train, "train")
    hist = {"wall": [time.time() - t0], "train": [fbest]}
    evals = 1
    while time.time() - t0 < budget_seconds:
        key, sub = jax.random.split(key)
        ks = jax.random.split(sub, len(best))
        cand = {k: best[k] + sigma * jax.random.normal(kk, jnp.shape(best[k]))
                for k, kk in zip(best, ks, strict=True)}
        f, _, _ = problem.objective(to_gains(problem.par, cand), problem.train, "train")
        evals += 1
        if math.isfinite(f) and f < fbest:
            best, fbest = cand, f
            hist["wall"].append(time.time() - t0)
            hist["train"].append(f)
        if progress:
            print(f"\r  random search: {evals} evaluations, best training objective {fbest:.4g} "
                  f"{time.time() - t0:.0f}s", end="", flush=True)
    if progress:
        print()
    val, terms, _ = problem.raw_objective(best)
    return {"raw": best, "train": fbest, "validation": val, "validation_terms": terms,
            "evaluations": evals, "history": hist, "wall": time.time() - t0}
