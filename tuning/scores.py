"""Scores of gains on a set of realizations, as the reports tabulate them.

:func:`metric_row` sums up the metrics of a batch (failures and means over the runs that did
not diverge); :func:`trajectories` records a batch's runs for the figures' bands.
"""

from __future__ import annotations

import jax
import numpy as np

from vntsmc_jax import failures

__all__ = ["metric_row", "rollouts", "trajectories"]


def metric_row(name: str, objective: float, m, lost_error: float | None = None) -> dict:
    """Summary of metrics (B, ...) for the report table.

    ``diverged``, ``lost`` (tracking lost: error after the settle time above
    ``lost_error``, :func:`~vntsmc_jax.failures`) and ``failed`` (both) are counts; the
    means are over the runs that did not diverge.
    """
    fl = failures(m, lost_error)
    ok = ~np.asarray(fl.diverged)
    sel = lambda a: np.asarray(a)[ok] if ok.any() else np.asarray(a)  # noqa: E731
    return {
        "name": name, "objective": objective,
        "mse": sel(m.mse_settled).mean(0).tolist(),
        "tv": sel(m.torque_variation).mean(0).tolist(),
        "max_err_p95": np.percentile(sel(m.max_error_settled), 95, axis=0).tolist(),
        "sat_frac": float(sel(m.saturated_fraction).mean()), "diverged": int((~ok).sum()),
        "lost": int(np.asarray(fl.lost).sum()), "failed": int(np.asarray(fl.failed).sum()),
        "realizations": int(ok.size),
    }


def rollouts(loop, gains, batch):
    """Recorded rollouts of every realization of ``batch`` under ``gains`` (traceable: the
    body of :func:`trajectories`, for callers that batch it further)."""
    return jax.vmap(lambda r: loop.rollout(gains, r.true_params, r.model_params, r.x0,
                                           r.disturbance_params, r.measurement_params))(batch)


def trajectories(loop, gains, batch):
    """Recorded trajectories of a batch (for bands); ``loop`` should decimate records."""
    return jax.jit(lambda b: rollouts(loop, gains, b))(batch)
