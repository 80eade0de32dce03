"""Uncertainty realizations for tuning: a batch of ``(true, model, x0, disturbance)`` pytrees.

A realization is everything one closed-loop run varies over.  This module gives the
nominal realization of a scenario and a small default uncertainty model for the
paper's arm (used until a library-wide model is chosen by the caller):

    k_j^true = k_j · U(1 - spread, 1 + spread)          j = 1..5
    q(0) = q0 + U(±q_spread),  q'(0) = q0' + U(±dq_spread)
    d_i(t) = a_i sin(ω_i t + φ_i),  a_i ~ U(0, amp),  ω_i ~ U(ω_lo, ω_hi),  φ_i ~ U(0, 2π)

Same key and arguments give bit-identical realizations.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from vntsmc_jax import PlantState

__all__ = ["Realization", "UncertaintyModel", "nominal", "sample", "take"]

Array = jax.Array


class Realization(NamedTuple):
    """One closed-loop run's varying inputs (leading axis B when batched)."""

    true_params: Any  # plant parameters of the simulated world
    model_params: Any  # parameters the controller believes
    x0: PlantState  # initial state, (n,) each
    disturbance_params: Any  # (a, ω, φ), each (n,), for sinusoidal_disturbance


class UncertaintyModel(NamedTuple):
    """Spreads of the default model (see module docs); all >= 0."""

    spread: float = 0.1  # relative spread of every true k_j (uniform)
    q_spread: float = 0.05  # rad
    dq_spread: float = 0.2  # rad/s
    amp: float = 2.0  # disturbance amplitude bound [N·m]
    omega: tuple = (0.5, 5.0)  # disturbance angular frequency range [rad/s]


def nominal(scenario) -> Realization:
    """The scenario's own realization: true and model parameters, x0, no disturbance."""
    n = scenario.plant.n
    z = jnp.zeros((n,))
    return Realization(scenario.true_params, scenario.model_params, scenario.x0, (z, z, z))


def sample(scenario, key: Array, count: int, model: UncertaintyModel = UncertaintyModel()):
    """``count`` realizations around ``scenario`` (batched :class:`Realization`, axis 0).

    >>> import jax
    >>> from vntsmc_jax import get_scenario
    >>> r = sample(get_scenario("arm"), jax.random.PRNGKey(0), 4)
    >>> r.x0.x1.shape
    (4, 2)
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    for k in ("spread", "q_spread", "dq_spread", "amp"):
        if not getattr(model, k) >= 0:
            raise ValueError(f"uncertainty spread {k!r} must be >= 0, got {getattr(model, k)}")
    n = scenario.plant.n
    kp, kq, kd, ka, kw, kf = jax.random.split(key, 6)
    leaves, tdef = jax.tree_util.tree_flatten(scenario.true_params)
    kps = jax.random.split(kp, len(leaves))
    u = lambda k, shape, lo, hi: jax.random.uniform(k, shape, minval=lo, maxval=hi)  # noqa: E731
    s = model.spread
    true = jax.tree_util.tree_unflatten(tdef, [
        jnp.asarray(leaf)[None] * u(kk, (count, *jnp.shape(leaf)), 1 - s, 1 + s)
        for leaf, kk in zip(leaves, kps, strict=True)
    ])
    x1 = jnp.asarray(scenario.x0.x1)[None] + u(kq, (count, n), -model.q_spread, model.q_spread)
    x2 = jnp.asarray(scenario.x0.x2)[None] + u(kd, (count, n), -model.dq_spread, model.dq_spread)
    dist = (u(ka, (count, n), 0.0, model.amp), u(kw, (count, n), *model.omega),
            u(kf, (count, n), 0.0, 2 * jnp.pi))
    mp = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(v, (count, *jnp.shape(v))),
                                scenario.model_params)
    return Realization(true, mp, PlantState(x1, x2), dist)


def take(batch: Realization, idx) -> Realization:
    """Rows ``idx`` of a batched realization."""
    return jax.tree_util.tree_map(lambda v: v[idx], batch)
