"""Drawing realizations, and the disturbance and measurement stages that consume them.

Realization ``i`` of a key is a function of ``(key, i)`` alone: its own key is
``jax.random.fold_in(key, i)`` and everything it holds is drawn from that key, so a
batch of any size, or any slice of rows drawn on its own (``start``), gives the same
rows bit for bit.  A process or a chunk of a large study therefore draws exactly its
own rows: ``sample_realizations(u, key, 4, sc, start=6)`` are rows 6..9 of
``sample_realizations(u, key, 10, sc)``.

>>> import jax, numpy as np
>>> from vntsmc_jax import get_scenario
>>> from vntsmc_jax.uncertainty import default_uncertainty
>>> sc = get_scenario("arm")
>>> whole = sample_realizations(default_uncertainty(sc), jax.random.key(0), 10, sc)
>>> part = sample_realizations(default_uncertainty(sc), jax.random.key(0), 4, sc, start=6)
>>> bool(np.array_equal(whole.true_params.k4[6:], part.true_params.k4))
True
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .._disturbance import harmonic
from .._plant import PlantState
from .._trig import sin
from ._files import validate_uncertainty
from ._model import (
    DisturbanceParams,
    MeasurementParams,
    Realizations,
    Uncertainty,
    UncertaintyError,
)

__all__ = ["disturbance_torque", "noisy_measurement", "nominal_realizations",
           "realization_keys", "sample_realizations"]

Array = jax.Array
MAX_INDEX = 2**32  # fold_in takes 32-bit data: realization indices are below this


def _harmonics(params: DisturbanceParams):
    return params.amplitude, params.omega, params.phase


def _step(params: DisturbanceParams, t: Array) -> Array:
    on = (t >= params.step_time).astype(params.step_height.dtype)
    return params.step_height * on


@harmonic(_harmonics, _step)
def disturbance_torque(params: DisturbanceParams, t: Array) -> Array:
    """The sampled disturbance at time ``t``: (n,); pass as ``ClosedLoop(disturbance=...)``.

    A :class:`~vntsmc_jax._disturbance.Harmonic`: a loop built with it advances the
    sinusoids by rotation on the sample grid and evaluates the step directly, equal to this
    direct evaluation to rounding (``disturbance_torque.direct``: the loop evaluates it
    directly at every integrator stage).

    Args:
        params: one realization's :class:`DisturbanceParams` (no batch axis).
        t: () time [s].

    Returns:
        (n,) torque ``Σ_j a_j sin(ω_j t + φ_j) + h·[t >= t_on]``.

    >>> import jax.numpy as jnp
    >>> p = DisturbanceParams(jnp.ones((1, 2)), jnp.ones((1, 2)), jnp.zeros((1, 2)),
    ...                       jnp.asarray([0.5, 0.0]), jnp.asarray(1.0))
    >>> disturbance_torque(p, jnp.asarray(2.0)).round(4).tolist()
    [1.4093, 0.9093]
    """
    d = _step(params, t)
    if params.amplitude.shape[0]:
        d = d + jnp.sum(params.amplitude * sin(params.omega * t + params.phase), axis=0)
    return d


def noisy_measurement(params: MeasurementParams, x: PlantState, k: Array) -> PlantState:
    """``y_k = x(t_k) + σ ⊙ ξ_k``, ``ξ_k ~ N(0, I)`` from ``fold_in(key, k)``.

    Pass as ``ClosedLoop(measurement=noisy_measurement)``.

    Args:
        params: one realization's :class:`MeasurementParams`.
        x: the true state at ``t_k`` (x1, x2: (n,)).
        k: () sample index.

    Returns:
        The measured :class:`~vntsmc_jax.PlantState`.

    >>> import jax, jax.numpy as jnp
    >>> p = MeasurementParams(jax.random.key(0), jnp.zeros(2), jnp.zeros(2))
    >>> x = PlantState(jnp.ones(2), jnp.zeros(2))
    >>> noisy_measurement(p, x, jnp.asarray(3)).x1.tolist()
    [1.0, 1.0]
    """
    xi = jax.random.normal(jax.random.fold_in(params.key, k), (2,) + x.x1.shape, x.x1.dtype)
    return PlantState(x.x1 + params.x1_std * xi[0], x.x2 + params.x2_std * xi[1])


def _xi(key, shape, distribution, dtype):
    if distribution == "uniform":
        return jax.random.uniform(key, shape, dtype, -1.0, 1.0)
    return jax.random.truncated_normal(key, -3.0, 3.0, shape, dtype)


def _perturb(params, spreads: tuple, key):
    """``params`` with multiplicative spreads applied (one realization)."""
    keys = jax.random.split(key, max(len(spreads), 1))
    out = {}
    for sp, k in zip(spreads, keys, strict=False):
        v = jnp.asarray(getattr(params, sp.field))
        shape = v.shape if sp.independent else ()
        out[sp.field] = v * (1.0 + sp.spread * _xi(k, shape, sp.distribution, v.dtype))
    return params._replace(**out)


def _arr(v, n, dtype):
    return jnp.zeros((n,), dtype) if v is None else jnp.asarray(v, dtype)


def _disturbance(u: Uncertainty, k_sin, k_noise, k_step, n: int, dtype) -> DisturbanceParams:
    amps, omegas, phases = [], [], []
    if u.sinusoid is not None:
        s = u.sinusoid
        ka, kf, kp = jax.random.split(k_sin, 3)
        shape = (s.components, n)
        amps.append(_arr(s.amplitude, n, dtype)[None] * jax.random.uniform(ka, shape, dtype))
        f = jax.random.uniform(kf, shape, dtype, s.frequency[0], s.frequency[1])
        omegas.append(2.0 * math.pi * f)
        phases.append(jax.random.uniform(kp, shape, dtype, 0.0, 2.0 * math.pi))
    if u.noise is not None:
        s = u.noise
        kf, kp = jax.random.split(k_noise)
        shape = (s.components, n)
        amps.append(jnp.broadcast_to(
            _arr(s.std, n, dtype)[None] * math.sqrt(2.0 / s.components), shape))
        omegas.append(2.0 * math.pi * jax.random.uniform(kf, shape, dtype, 0.0, s.cutoff))
        # cos(θ) = sin(θ + π/2): the random phase makes the offset immaterial.
        phases.append(jax.random.uniform(kp, shape, dtype, 0.0, 2.0 * math.pi))
    if amps:
        dist = [jnp.concatenate(v, axis=0) for v in (amps, omegas, phases)]
    else:
        dist = [jnp.zeros((0, n), dtype)] * 3
    if u.step is not None:
        kh, kt = jax.random.split(k_step)
        h = _arr(u.step.height, n, dtype) * jax.random.uniform(kh, (n,), dtype, -1.0, 1.0)
        t_on = jax.random.uniform(kt, (), dtype, u.step.time[0], u.step.time[1])
    else:
        h, t_on = jnp.zeros((n,), dtype), jnp.asarray(jnp.inf, dtype)
    return DisturbanceParams(*dist, h, t_on)


def _one(u: Uncertainty, scenario, key) -> Realizations:
    """Realization of its own ``key`` (no batch axis)."""
    n = scenario.plant.n
    dtype = jnp.asarray(scenario.x0.x1).dtype
    (k_true, k_model, k_pay, k_x0, k_sin, k_noise, k_step, k_meas) = jax.random.split(key, 8)
    true_params = _perturb(scenario.true_params, u.true_params, k_true)
    if u.payload is not None:
        mass = jax.random.uniform(k_pay, (), dtype, 0.0, u.payload.mass)
        true_params = scenario.payload(true_params, mass, u.payload, scenario.true_params)
    model_params = _perturb(scenario.model_params, u.model_params, k_model)
    kx1, kx2 = jax.random.split(k_x0)
    x1 = jnp.asarray(scenario.x0.x1, dtype)
    x2 = jnp.asarray(scenario.x0.x2, dtype)
    if u.x1_spread is not None:
        x1 = x1 + _arr(u.x1_spread, n, dtype) * _xi(kx1, (n,), u.initial_distribution, dtype)
    if u.x2_spread is not None:
        x2 = x2 + _arr(u.x2_spread, n, dtype) * _xi(kx2, (n,), u.initial_distribution, dtype)
    meas = MeasurementParams(k_meas, _arr(u.x1_std, n, dtype), _arr(u.x2_std, n, dtype))
    return Realizations(true_params, model_params, PlantState(x1, x2),
                        _disturbance(u, k_sin, k_noise, k_step, n, dtype), meas)


def realization_keys(key: Array, num: int, start=0) -> Array:
    """The keys of realizations ``start .. start + num - 1``: ``fold_in(key, i)``.

    Args:
        key: the study's PRNG key (typed ``jax.random.key`` or raw ``PRNGKey``).
        num: number of rows ``B``.
        start: index of the first row (an int, or a traced integer under ``jit``).

    Returns:
        (B,) keys (typed), or (B, 2) raw keys for a raw ``key``.

    >>> import jax
    >>> realization_keys(jax.random.key(0), 3, start=5).shape
    (3,)
    """
    if isinstance(start, int | np.integer):
        _check_rows(int(start), int(num))
    index = jnp.asarray(start, jnp.uint32) + jnp.arange(int(num), dtype=jnp.uint32)
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, index)


def _check_rows(start: int, num: int) -> None:
    if start < 0 or start + num > MAX_INDEX:
        raise UncertaintyError(
            f"realization indices must lie in [0, {MAX_INDEX}), got {start}..{start + num - 1}")


def sample_realizations(uncertainty: Uncertainty, key: Array, num: int, scenario, *,
                        start: int = 0) -> Realizations:
    """Draw realizations ``start .. start + num - 1`` of ``scenario`` under ``uncertainty``.

    Row ``b`` is realization ``start + b``, drawn from ``fold_in(key, start + b)`` alone:
    the same key gives bit-identical rows whatever ``num`` and however the rows are split.
    (Called eagerly, every operation runs elementwise on its own; inside ``jit`` XLA may
    fuse them and round the last bit differently, so draw the rows of one study one way.)

    Args:
        uncertainty: the description (see :func:`default_uncertainty`, :func:`load_uncertainty`).
        key: a JAX PRNG key.
        num: batch size ``B``.
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario` (nominal params and ``x0``).
        start: index of the first realization (a chunk or a process draws its own rows).

    Returns:
        :class:`Realizations` with leading axis ``B`` on every leaf.

    >>> import jax
    >>> from vntsmc_jax import get_scenario
    >>> from vntsmc_jax.uncertainty import ParamSpread
    >>> sc = get_scenario("arm")
    >>> u = Uncertainty(true_params=(ParamSpread("k4", 0.1),))
    >>> r = sample_realizations(u, jax.random.key(1), 4, sc)
    >>> bool(((r.true_params.k4 >= 0.9 * 74.48) & (r.true_params.k4 <= 1.1 * 74.48)).all())
    True
    """
    validate_uncertainty(uncertainty, scenario)
    num = int(num)
    if num < 1:
        raise UncertaintyError(f"number of realizations must be >= 1, got {num}")
    start = int(start)
    size = num if isinstance(key, jax.core.Tracer) else _block(start, num)
    keys = realization_keys(key, size, start)
    rows = jax.vmap(lambda k: _one(uncertainty, scenario, k))(keys)
    return rows if size == num else _head(rows, num)


#: Eager draws of up to ``MAX_BLOCK`` rows are made in blocks of at least ``MIN_BLOCK``
#: rows, rounded up to a power of two, and cut to the rows asked for: called eagerly, every
#: operation compiles a program for its batch size (about a hundred programs, seconds, per
#: new size), and rows do not depend on the batch they are drawn in (module docs), so a
#: handful of sizes serve every call.  Larger draws (a study's), and draws under ``jit``,
#: are made at the size asked for (no rows drawn in vain).
MIN_BLOCK = 64
MAX_BLOCK = 1024


def _block(start: int, num: int) -> int:
    if num > MAX_BLOCK:
        return num
    size = max(MIN_BLOCK, 1 << (num - 1).bit_length())
    return size if start + size <= MAX_INDEX else num


@partial(jax.jit, static_argnums=1)
def _head(rows, num: int):
    return jax.tree_util.tree_map(lambda x: x[:num], rows)


def nominal_realizations(scenario, num: int = 1) -> Realizations:
    """``num`` copies of the scenario's nominal case (no uncertainty).

    >>> from vntsmc_jax import get_scenario
    >>> nominal_realizations(get_scenario("arm"), 2).x0.x1.shape
    (2, 2)
    """
    return sample_realizations(Uncertainty(), jax.random.key(0), num, scenario)
