"""The uncertainty set as a box: one realization as a differentiable function of ``z ∈ [-1, 1]^d``.

:func:`sample_realizations` draws, for every realization, a fixed list of uniform or
truncated-normal numbers and maps them to the plant, its initial state and its disturbance.
An :class:`UncertaintyBox` names those numbers as coordinates of a box and
:func:`realization` is the map itself, pure and differentiable in ``z``: the sampler is this
map at the ``z`` it drew (:func:`latent_of_key` reproduces those draws; the tests check the
equality to rounding).  A worst-case search over the box (:mod:`tuning.attack`) therefore
searches exactly the set the Monte Carlo draws come from.

Coordinates (``box.names``; each present only where the model has that field), with the
value at ``z`` (``u = (z + 1) / 2 ∈ [0, 1]``; spreads are the model's, times ``scale``):

======================================  ======================================================
name                                    value
======================================  ======================================================
``k4`` (``inertia[0]`` if independent)  true param ``v (1 + s ξ)``; uniform ``ξ = z``, normal
                                        ``ξ = 3 z`` (``z = ±1`` is the sampler's ±3σ cut)
``model.k4``                            the same for a model (controller) param
``payload``                             mass ``m_max u`` kg (the arm's point mass, (P1))
``x1[i]``, ``x2[i]``                    initial state ``x0_i + s_i ξ`` (``ξ`` as above, by
                                        ``initial_distribution``)
``sin.amp[j,i]``                        amplitude ``a_i u`` of sinusoid ``j`` in channel ``i``
``sin.freq[j,i]``                       frequency ``f_lo + (f_hi - f_lo) u`` Hz
``sin.phase[j,i]``                      phase ``2π u`` rad
``noise.freq[j,i]``                     frequency ``cutoff · u`` Hz of noise component ``j``
``noise.phase[j,i]``                    phase ``2π u`` rad
``step.height[i]``                      height ``h_i z``
``step.time``                           switch-on time ``t_lo + (t_hi - t_lo) u`` s
======================================  ======================================================

Not coordinates:

* the **band-limited noise amplitude**: every component has the sampler's fixed amplitude
  ``σ_i √(2/M)`` (``M`` components), so the noise in channel ``i`` is bounded by
  ``|d_i| ≤ σ_i √(2M)`` whatever ``z`` (:func:`noise_bound`); the box moves its
  frequencies and phases only, as the sampler does;
* the **measurement noise** (white, fresh at every sample): the box keeps its standard
  deviations (times ``scale``) and fixes its key, ``jax.random.key(measurement_seed)``
  (default 0), so one ``z`` is one deterministic closed loop and its gradient is that of
  a fixed noise sequence; ``measurement_seed=None`` switches it off (the nominal, zero
  noise).

A coordinate whose width is 0 (a zero spread) is kept and has no effect, so the layout of
``z`` is that of the sampler's draws.  The step's switch-on time moves the disturbance
discontinuously: its pathwise derivative is 0 (a forward search still moves it).

>>> from vntsmc_jax import get_scenario
>>> box = uncertainty_box(get_scenario("arm"))
>>> box.dim, box.names[:7]
(48, ('k1', 'k2', 'k3', 'k4', 'k5', 'payload', 'x1[0]'))
>>> import jax.numpy as jnp
>>> r = realization(box, jnp.zeros(box.dim).at[box.index("k4")].set(-1.0))
>>> round(float(r.true_params.k4 / get_scenario("arm").true_params.k4), 6)  # k4 -20 %, payload 0.1 kg
0.810673
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._plant import PlantState
from ._files import validate_uncertainty
from ._model import DisturbanceParams, MeasurementParams, Realizations, Uncertainty
from ._scale import scale_uncertainty

__all__ = ["Coordinate", "UncertaintyBox", "describe", "latent_of_key", "noise_bound",
           "physical", "realization", "uncertainty_box"]

Array = jax.Array
TWO_PI = 2.0 * math.pi


class Coordinate(NamedTuple):
    """One coordinate of the box: its name, what it moves, and its values at ``z = ∓1``."""

    name: str
    kind: str  # "param", "model", "payload", "x1", "x2", "sin.amp", ..., "step.time"
    low: float  # physical value at z = -1 (param: relative factor; x: absolute)
    high: float  # physical value at z = +1
    unit: str = ""


@dataclasses.dataclass(frozen=True)
class UncertaintyBox:
    """The box of an uncertainty model over a scenario (static, hashable).

    Build it with :func:`uncertainty_box`.  ``uncertainty`` is the model already scaled by
    ``scale``, ``base`` the model before scaling; ``scenario`` gives the nominal values
    (kept out of the hash: boxes compare by the scenario's name, the models, ``scale`` and
    ``measurement_seed``).  :attr:`family` is the same without the scale: the boxes of one
    family differ only by the factor on ``base``'s spreads, which :func:`realization` takes
    as a (traceable) argument.
    """

    scenario: Any = dataclasses.field(compare=False, repr=False)
    uncertainty: Uncertainty
    scale: float
    measurement_seed: int | None
    coordinates: tuple
    scenario_name: str
    base: Uncertainty = dataclasses.field(repr=False)

    @property
    def family(self) -> tuple:
        """Hashable key of the boxes that differ from this one by ``scale`` only: the
        scenario's name, the unscaled model and the measurement seed."""
        return (self.scenario_name, self.base, self.measurement_seed)

    @property
    def names(self) -> tuple[str, ...]:
        """The coordinates' names, in the order of ``z``."""
        return tuple(c.name for c in self.coordinates)

    @property
    def dim(self) -> int:
        """``d``, the number of coordinates."""
        return len(self.coordinates)

    def index(self, name: str) -> int:
        """Position of coordinate ``name`` in ``z`` (``ValueError`` for an unknown name)."""
        names = self.names
        if name not in names:
            raise ValueError(f"unknown uncertainty coordinate {name!r}; the box of "
                             f"{self.scenario_name!r} has {', '.join(names)}")
        return names.index(name)

    def check(self, z, *, batch: bool = False) -> np.ndarray:
        """``z`` as a float array, checked eagerly: shape ``(d,)`` (``(B, d)`` with
        ``batch``), finite, inside ``[-1, 1]``.  Raises ``ValueError``."""
        a = np.asarray(z, dtype=float)
        want = "(B, %d)" % self.dim if batch else "(%d,)" % self.dim
        if a.ndim != (2 if batch else 1) or a.shape[-1] != self.dim:
            raise ValueError(f"z must have shape {want} for this box of {self.dim} "
                             f"coordinates, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("z must be finite")
        if np.any(np.abs(a) > 1.0):
            worst = float(np.max(np.abs(a)))
            raise ValueError(f"z must lie in [-1, 1] in every coordinate, got |z| = {worst:g}")
        return a


def _xi_scale(distribution: str) -> float:
    return 1.0 if distribution == "uniform" else 3.0


def _layout(u: Uncertainty, scenario) -> tuple:
    n = scenario.plant.n
    unit = getattr(scenario, "x1_unit", "") or ""
    torque = getattr(scenario, "u_unit", "") or ""
    coords = []
    for prefix, kind, spreads, params in (("", "param", u.true_params, scenario.true_params),
                                          ("model.", "model", u.model_params,
                                           scenario.model_params)):
        for sp in spreads:
            shape = np.shape(getattr(params, sp.field)) if sp.independent else ()
            w = _xi_scale(sp.distribution) * float(sp.spread)
            for idx in np.ndindex(*shape):
                suffix = "[" + ",".join(map(str, idx)) + "]" if idx else ""
                coords.append(Coordinate(prefix + sp.field + suffix, kind, 1.0 - w, 1.0 + w))
    if u.payload is not None:
        coords.append(Coordinate("payload", "payload", 0.0, float(u.payload.mass), "kg"))
    for name, spread in (("x1", u.x1_spread), ("x2", u.x2_spread)):
        if spread is None:
            continue
        x0 = np.asarray(getattr(scenario.x0, name), dtype=float)
        w = _xi_scale(u.initial_distribution)
        for i in range(n):
            un = unit if name == "x1" else (unit + "/s" if unit else "")
            coords.append(Coordinate(f"{name}[{i}]", name, float(x0[i] - w * spread[i]),
                                     float(x0[i] + w * spread[i]), un))
    if u.sinusoid is not None:
        s = u.sinusoid
        for part, lo, hi, un in (("amp", lambda i: 0.0, lambda i: float(s.amplitude[i]), torque),
                                 ("freq", lambda i: float(s.frequency[0]),
                                  lambda i: float(s.frequency[1]), "Hz"),
                                 ("phase", lambda i: 0.0, lambda i: TWO_PI, "rad")):
            for j in range(s.components):
                for i in range(n):
                    coords.append(Coordinate(f"sin.{part}[{j},{i}]", f"sin.{part}", lo(i),
                                             hi(i), un))
    if u.noise is not None:
        s = u.noise
        for part, hi, un in (("freq", float(s.cutoff), "Hz"), ("phase", TWO_PI, "rad")):
            for j in range(s.components):
                for i in range(n):
                    coords.append(Coordinate(f"noise.{part}[{j},{i}]", f"noise.{part}", 0.0,
                                             hi, un))
    if u.step is not None:
        for i in range(n):
            h = float(u.step.height[i])
            coords.append(Coordinate(f"step.height[{i}]", "step.height", -h, h, torque))
        coords.append(Coordinate("step.time", "step.time", float(u.step.time[0]),
                                 float(u.step.time[1]), "s"))
    return tuple(coords)


def uncertainty_box(scenario, uncertainty: Uncertainty | None = None, *, scale: float = 1.0,
                    measurement_seed: int | None = 0) -> UncertaintyBox:
    """The box of ``uncertainty`` (default: the scenario's) with every spread times ``scale``.

    ``scale`` is :func:`~vntsmc_jax.uncertainty.scale_uncertainty`'s factor, so
    ``scale=1.5`` is the stress set of a tuning run (``tuning.defaults.STRESS_FACTOR``)
    exactly: the same scaled model, the same map.

    Args:
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario`.
        uncertainty: an :class:`Uncertainty` (``None``: :func:`default_uncertainty`).
        scale: a finite number > 0.
        measurement_seed: the fixed key of the measurement noise (``None``: no noise).

    Raises:
        ValueError: a scale that is not a finite number > 0, a model that does not fit
            the scenario (:class:`~vntsmc_jax.uncertainty.UncertaintyError`), or a
            measurement seed that is not an int.
    """
    from ._model import default_uncertainty

    s = float(scale) if isinstance(scale, int | float) and not isinstance(scale, bool) else None
    if s is None or not (math.isfinite(s) and s > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    if measurement_seed is not None and (isinstance(measurement_seed, bool)
                                         or not isinstance(measurement_seed, int | np.integer)):
        raise ValueError(f"measurement_seed must be an int or None, got {measurement_seed!r}")
    u = default_uncertainty(scenario) if uncertainty is None else uncertainty
    validate_uncertainty(u, scenario)
    base = u
    u = _scaled_checked(base, s, scenario)
    return UncertaintyBox(scenario, u, s, None if measurement_seed is None
                          else int(measurement_seed), _layout(u, scenario), scenario.name,
                          base)


def _scaled_checked(base: Uncertainty, s: float, scenario) -> Uncertainty:
    u = scale_uncertainty(base, s)
    validate_uncertainty(u, scenario)
    return u


# -- the map ----------------------------------------------------------------------------------
class _Cursor:
    """Hands out consecutive slices of ``z`` in layout order."""

    def __init__(self, z):
        self.z, self.at = z, 0

    def take(self, shape=()):
        size = int(np.prod(shape)) if shape else 1
        v = self.z[self.at:self.at + size]
        self.at += size
        return v.reshape(shape)


def _unit(z):
    return 0.5 * (z + 1.0)


def _perturb(params, spreads, cur: _Cursor, f):
    out = {}
    for sp in spreads:
        v = jnp.asarray(getattr(params, sp.field))
        shape = v.shape if sp.independent else ()
        xi = _xi_scale(sp.distribution) * cur.take(shape)
        out[sp.field] = v * (1.0 + (f * sp.spread).astype(v.dtype) * xi.astype(v.dtype))
    return params._replace(**out)


def _arr(v, n, dtype):
    return jnp.zeros((n,), dtype) if v is None else jnp.asarray(v, dtype)


def _factor(box: UncertaintyBox, scale):
    """The factor on ``box.base``'s spreads: ``box.scale``, or ``scale`` (checked as
    :func:`uncertainty_box` checks it when concrete)."""
    if scale is None:
        return box.scale
    if not isinstance(scale, jax.core.Tracer):
        s = float(np.asarray(scale)) if np.ndim(scale) == 0 else None
        if s is None or not (math.isfinite(s) and s > 0):
            raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
        _scaled_checked(box.base, s, box.scenario)
    return scale


def realization(box: UncertaintyBox, z, *, scale=None) -> Realizations:
    """The realization at ``z``: a :class:`Realizations` row (no batch axis).

    Pure and differentiable in ``z`` (``jax.grad``, ``jax.vmap`` over a batch of ``z``;
    ``jax.tree.map(lambda v: v[None], r)`` makes a batch of one for
    :func:`~vntsmc_jax.batch_metrics`).  A concrete ``z`` is checked eagerly
    (:meth:`UncertaintyBox.check`); a traced one must have shape ``(d,)``.

    The map reads the unscaled model ``box.base`` and multiplies each of its spreads by
    the factor where it enters, in the order :func:`~vntsmc_jax.uncertainty.scale_uncertainty`
    and the sampler use (``(factor · spread) · ξ``), so the values are those of the scaled
    model.  ``scale`` (default ``box.scale``) may be a traced scalar: one compiled program
    then serves every box of ``box.family``; ``realization(box, z, scale=s)`` equals
    ``realization(uncertainty_box(scenario, box.base, scale=s), z)``.

    Args:
        box: an :class:`UncertaintyBox`.
        z: (d,) latent coordinates in ``[-1, 1]``.
        scale: the factor on ``box.base``'s spreads (``None``: ``box.scale``); a concrete
            value is checked as :func:`uncertainty_box` checks it, a traced one is not.
    """
    if not isinstance(z, jax.core.Tracer):
        box.check(z)
    f = _factor(box, scale)
    sc, u = box.scenario, box.base
    n = sc.plant.n
    dtype = jnp.asarray(sc.x0.x1).dtype
    z = jnp.asarray(z, dtype)
    if z.shape != (box.dim,):
        raise ValueError(f"z must have shape ({box.dim},), got {z.shape}")
    f = jnp.asarray(f, dtype)
    cur = _Cursor(z)
    true_params = _perturb(sc.true_params, u.true_params, cur, f)
    model_params = _perturb(sc.model_params, u.model_params, cur, f)
    if u.payload is not None:
        mass = (f * u.payload.mass) * _unit(cur.take())
        true_params = sc.payload(true_params, mass, u.payload, sc.true_params)
    x1 = jnp.asarray(sc.x0.x1, dtype)
    x2 = jnp.asarray(sc.x0.x2, dtype)
    w = _xi_scale(u.initial_distribution)
    if u.x1_spread is not None:
        x1 = x1 + (f * _arr(u.x1_spread, n, dtype)) * (w * cur.take((n,)))
    if u.x2_spread is not None:
        x2 = x2 + (f * _arr(u.x2_spread, n, dtype)) * (w * cur.take((n,)))
    amps, omegas, phases = [], [], []
    if u.sinusoid is not None:
        s = u.sinusoid
        shape = (s.components, n)
        amps.append((f * _arr(s.amplitude, n, dtype))[None] * _unit(cur.take(shape)))
        lo, hi = float(s.frequency[0]), float(s.frequency[1])
        omegas.append(TWO_PI * (lo + (hi - lo) * _unit(cur.take(shape))))
        phases.append(TWO_PI * _unit(cur.take(shape)))
    if u.noise is not None:
        s = u.noise
        shape = (s.components, n)
        amps.append(jnp.broadcast_to(
            (f * _arr(s.std, n, dtype))[None] * math.sqrt(2.0 / s.components), shape))
        omegas.append(TWO_PI * (float(s.cutoff) * _unit(cur.take(shape))))
        phases.append(TWO_PI * _unit(cur.take(shape)))
    if amps:
        dist = [jnp.concatenate(v, axis=0) for v in (amps, omegas, phases)]
    else:
        dist = [jnp.zeros((0, n), dtype)] * 3
    if u.step is not None:
        h = (f * _arr(u.step.height, n, dtype)) * cur.take((n,))
        lo, hi = float(u.step.time[0]), float(u.step.time[1])
        t_on = lo + (hi - lo) * _unit(cur.take())
    else:
        h, t_on = jnp.zeros((n,), dtype), jnp.asarray(jnp.inf, dtype)
    assert cur.at == box.dim, (cur.at, box.dim)
    if box.measurement_seed is None:
        meas = MeasurementParams(jax.random.key(0), jnp.zeros((n,), dtype),
                                 jnp.zeros((n,), dtype))
    else:
        meas = MeasurementParams(jax.random.key(box.measurement_seed),
                                 f * _arr(u.x1_std, n, dtype), f * _arr(u.x2_std, n, dtype))
    return Realizations(true_params, model_params, PlantState(x1, x2),
                        DisturbanceParams(*dist, h, t_on), meas)


def noise_bound(box: UncertaintyBox) -> tuple | None:
    """``σ_i √(2M)``: the bound on the band-limited noise in each channel (``None``: none)."""
    s = box.uncertainty.noise
    if s is None:
        return None
    return tuple(float(v) * math.sqrt(2.0 * s.components) for v in s.std)


# -- the sampler's draws as z -------------------------------------------------------------------
def _xi_draw(key, shape, distribution, dtype):
    if distribution == "uniform":
        return jax.random.uniform(key, shape, dtype, -1.0, 1.0)
    return jax.random.truncated_normal(key, -3.0, 3.0, shape, dtype) / 3.0


def _spread_draws(params, spreads, key, dtype):
    keys = jax.random.split(key, max(len(spreads), 1))
    out = []
    for sp, k in zip(spreads, keys, strict=False):
        v = jnp.asarray(getattr(params, sp.field))
        shape = v.shape if sp.independent else ()
        out.append(_xi_draw(k, shape, sp.distribution, v.dtype).reshape(-1).astype(dtype))
    return out


def _latent_one(box: UncertaintyBox, key) -> Array:
    """The sampler's draws of one realization key, as ``z`` (mirrors its key splits)."""
    sc, u = box.scenario, box.uncertainty
    n = sc.plant.n
    dtype = jnp.asarray(sc.x0.x1).dtype
    (k_true, k_model, k_pay, k_x0, k_sin, k_noise, k_step, _) = jax.random.split(key, 8)
    parts = _spread_draws(sc.true_params, u.true_params, k_true, dtype)
    parts += _spread_draws(sc.model_params, u.model_params, k_model, dtype)
    if u.payload is not None:
        parts.append(jax.random.uniform(k_pay, (1,), dtype) * 2.0 - 1.0)
    kx1, kx2 = jax.random.split(k_x0)
    for spread, k in ((u.x1_spread, kx1), (u.x2_spread, kx2)):
        if spread is not None:
            parts.append(_xi_draw(k, (n,), u.initial_distribution, dtype))
    if u.sinusoid is not None:
        shape = (u.sinusoid.components, n)
        for k in jax.random.split(k_sin, 3):
            parts.append((jax.random.uniform(k, shape, dtype) * 2.0 - 1.0).reshape(-1))
    if u.noise is not None:
        shape = (u.noise.components, n)
        for k in jax.random.split(k_noise):
            parts.append((jax.random.uniform(k, shape, dtype) * 2.0 - 1.0).reshape(-1))
    if u.step is not None:
        kh, kt = jax.random.split(k_step)
        parts.append(jax.random.uniform(kh, (n,), dtype, -1.0, 1.0))
        parts.append(jax.random.uniform(kt, (1,), dtype) * 2.0 - 1.0)
    if not parts:
        return jnp.zeros((0,), dtype)
    return jnp.concatenate([jnp.reshape(p, (-1,)) for p in parts])


def latent_of_key(box: UncertaintyBox, key, num: int, *, start: int = 0) -> np.ndarray:
    """``z`` (num, d) of realizations ``start .. start + num - 1`` that
    :func:`~vntsmc_jax.uncertainty.sample_realizations` draws from ``key`` with the box's
    scaled model: ``realization(box, z[b])`` equals its row ``b`` to rounding (the
    measurement-noise key aside: the sampler draws one per realization, the box fixes it).

    The uniform draws are the sampler's own (same keys, same calls), mapped affinely onto
    ``[-1, 1]``; a truncated normal ``ξ`` is ``3 z``.
    """
    from ._sampling import realization_keys

    keys = realization_keys(key, int(num), int(start))
    z = np.asarray(jax.vmap(lambda k: _latent_one(box, k))(keys))
    return np.clip(z, -1.0, 1.0)


# -- reading a point of the box --------------------------------------------------------------
def _tolist(v):
    a = np.asarray(v, dtype=float)
    return a.tolist()


def physical(box: UncertaintyBox, z) -> dict:
    """The plant at ``z`` in physical values, JSON-able, enough to replay it elsewhere.

    Keys: ``true_params`` and ``model_params`` (``{field: value or list}``), ``x0``
    (``{"x1": [...], "x2": [...]}``), ``payload_kg`` (or ``None``), ``disturbance``:
    ``{"formula", "sinusoid": {amplitude, frequency_hz, phase_rad}, "noise": {amplitude,
    frequency_hz, phase_rad}, "step": {height, time_s}}`` (arrays ``[component][channel]``;
    the torque is ``Σ_j a_j sin(2π f_j t + φ_j) + h·[t >= t_on]`` over sinusoid and noise
    components), ``measurement_noise`` (``{x1_std, x2_std, seed}``: white noise, the key of
    JAX's generator), ``scale`` and ``scenario``.
    """
    z = box.check(z)
    r = realization(box, z)
    u = box.uncertainty
    d = r.disturbance_params
    amp, om, ph = (np.asarray(v, dtype=float) for v in (d.amplitude, d.omega, d.phase))
    ks = u.sinusoid.components if u.sinusoid is not None else 0

    def comp(sl):
        return {"amplitude": amp[sl].tolist(), "frequency_hz": (om[sl] / TWO_PI).tolist(),
                "phase_rad": ph[sl].tolist()}

    step_t = float(d.step_time)
    payload = None
    if u.payload is not None:
        payload = float(u.payload.mass * 0.5 * (z[box.index("payload")] + 1.0))
    return {
        "scenario": box.scenario_name,
        "scale": box.scale,
        "true_params": {f: _tolist(v) for f, v in zip(r.true_params._fields, r.true_params,
                                                      strict=True)},
        "model_params": {f: _tolist(v) for f, v in zip(r.model_params._fields, r.model_params,
                                                       strict=True)},
        "payload_kg": payload,
        "x0": {"x1": _tolist(r.x0.x1), "x2": _tolist(r.x0.x2)},
        "disturbance": {
            "formula": "d(t) = sum_j a_j sin(2 pi f_j t + phi_j) + h [t >= t_on]",
            "sinusoid": comp(slice(0, ks)) if u.sinusoid is not None else None,
            "noise": comp(slice(ks, None)) if u.noise is not None else None,
            "step": {"height": _tolist(d.step_height),
                     "time_s": step_t if math.isfinite(step_t) else None},
        },
        "measurement_noise": {"x1_std": _tolist(r.measurement_params.x1_std),
                              "x2_std": _tolist(r.measurement_params.x2_std),
                              "seed": box.measurement_seed},
    }


def _value_text(c: Coordinate, zi: float, box: UncertaintyBox) -> str:
    t = 0.5 * (zi + 1.0)
    value = c.low + (c.high - c.low) * t
    if c.kind in ("param", "model"):
        return f"{100.0 * (value - 1.0):+.1f} %"
    if c.kind in ("x1", "x2"):
        nominal = 0.5 * (c.low + c.high)
        unit = f" {c.unit}" if c.unit else ""
        return f"{value:.4g}{unit} ({value - nominal:+.3g})"
    if c.kind == "step.height":
        value = c.high * zi
    unit = f" {c.unit}" if c.unit else ""
    return f"{value:.4g}{unit}"


def describe(box: UncertaintyBox, z, names=None) -> dict:
    """Human-readable values of ``z``: ``{name: text}`` (``"k4": "-20.0 %"``,
    ``"payload": "0.2 kg"``, ...), in the box's order, or of ``names`` only (an unknown
    name is a ``ValueError``)."""
    z = box.check(z)
    chosen = box.names if names is None else tuple(names)
    idx = [box.index(nm) for nm in chosen]
    return {box.coordinates[i].name: _value_text(box.coordinates[i], float(z[i]), box)
            for i in idx}
