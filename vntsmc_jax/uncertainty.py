"""Uncertainty models: what varies between realizations of a study, and how it is sampled.

An :class:`Uncertainty` is a static, hashable description.  :func:`sample_realizations`
turns it, a PRNG key and a :class:`~vntsmc_jax.scenarios.Scenario` into a batch of
:class:`Realizations`, one plain pytree per realization with a leading batch axis ``B``,
each leaf exactly what :meth:`~vntsmc_jax.ClosedLoop.rollout` accepts.  The same key
and description give bit-identical realizations.

What varies (each optional):

* **parameters** (true plant and/or controller model): named fields of the scenario's
  params NamedTuple are multiplied by ``1 + spread·ξ``, ``ξ ~ U(-1, 1)`` (``"uniform"``)
  or ``ξ ~ N(0, 1)`` truncated to ``±3`` (``"normal"``), one factor per field
  (``independent=True``: one per element).  Works for any plant (arm ``k1..k5``,
  a spacecraft's inertia fields, ...).
* **payload** (arm only): a point mass ``m ~ U(0, mass)`` at the tip of link 2 adds, with
  link lengths ``l1``, ``l2`` and gravity ``g``,

      Δk1 = m (l1² + l2²),  Δk2 = m l1 l2,  Δk3 = m l2²,  Δk4 = m g l1,  Δk5 = m g l2   (P1)

  (the point-mass terms of (48)).  Defaults ``l1 = k2 g / k5 ≈ 0.81 m`` (from the paper's
  true ``k``) and ``l2 = 3 k3 g / (2 k5) ≈ 1.81 m`` (link 2 as a uniform rod).
* **initial state**: ``x0 + spread·ξ`` per component (``x1_spread``, ``x2_spread``).
* **disturbance torques** ``d(t)`` in the plant's ``n`` input channels, the sum of
  ``sinusoid`` (amplitude ``U(0, a_i)``, frequency ``U(f_lo, f_hi)`` Hz, phase ``U(0, 2π)``,
  ``components`` per channel), ``noise`` (band-limited Gaussian noise of standard deviation
  ``σ_i`` and bandwidth ``cutoff`` Hz, as the random-phase sum of ``components`` cosines
  with frequencies ``U(0, cutoff)``: ``Σ σ √(2/M) cos(ω_j t + φ_j)``) and ``step`` (height
  ``U(-h_i, h_i)`` switched on at ``t ~ U(t_lo, t_hi)``).
* **measurement noise** on ``x1`` and ``x2``: white Gaussian, standard deviations
  ``x1_std``, ``x2_std``, drawn inside the loop from a per-realization key.

Files (TOML or JSON, same keys; unknown keys, negative spreads and wrong lengths are
errors)::

    [true_params]                # multiplicative spread per field
    k1 = 0.1                     # uniform ±10 %
    k4 = { spread = 0.05, distribution = "normal" }
    [payload]                    # arm only
    mass = 0.5                   # kg, U(0, 0.5)
    [initial_state]
    x1_spread = [0.05, 0.05]
    [disturbance.sinusoid]
    amplitude = [2.0, 1.0]
    frequency = [0.5, 5.0]
    [measurement_noise]
    x1_std = 1e-4

>>> import jax
>>> from vntsmc_jax import get_scenario
>>> from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations
>>> sc = get_scenario("arm")
>>> r = sample_realizations(default_uncertainty(sc), jax.random.key(0), 8, sc)
>>> r.x0.x1.shape, r.true_params.k4.shape
((8, 2), (8,))
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._plant import PlantState
from ._trig import sin

__all__ = [
    "DisturbanceParams",
    "MeasurementParams",
    "ParamSpread",
    "Realizations",
    "Uncertainty",
    "UncertaintyError",
    "default_uncertainty",
    "disturbance_torque",
    "load_uncertainty",
    "noisy_measurement",
    "sample_realizations",
    "uncertainty_from_dict",
]

Array = jax.Array
DISTRIBUTIONS = ("uniform", "normal")
GRAVITY = 9.81  # default gravity of a Payload [m/s²]


class UncertaintyError(ValueError):
    """Raised for an uncertainty description that cannot be sampled."""


# -- the description (static, hashable) -------------------------------------------------------
class ParamSpread(NamedTuple):
    """Multiplicative spread of one params field: ``value · (1 + spread · ξ)``."""

    field: str
    spread: float
    distribution: str = "uniform"  # "uniform": ξ ~ U(-1, 1); "normal": ξ ~ N(0, 1) cut at ±3
    independent: bool = False  # one factor per element instead of one per field


class Payload(NamedTuple):
    """Arm only: point mass ``U(0, mass)`` kg at the tip of link 2, mapped by (P1)."""

    mass: float
    l1: float | None = None  # m; None: k2 g / k5 of the nominal true params
    l2: float | None = None  # m; None: 3 k3 g / (2 k5) (uniform rod)
    g: float = GRAVITY


class Sinusoid(NamedTuple):
    amplitude: tuple  # (n,) maximum amplitude per channel
    frequency: tuple = (0.5, 5.0)  # Hz range
    components: int = 1


class Noise(NamedTuple):
    std: tuple  # (n,)
    cutoff: float = 20.0  # Hz
    components: int = 8


class Step(NamedTuple):
    height: tuple  # (n,) maximum |height|
    time: tuple = (0.5, 3.0)  # s range of the switch-on time


class Uncertainty(NamedTuple):
    """What varies across realizations (see the module docs).  All fields are static.

    ``x1_spread``/``x2_spread``/``x1_std``/``x2_std`` are ``None`` or tuples of ``n`` floats.
    """

    true_params: tuple = ()  # ParamSpread, ...
    model_params: tuple = ()  # ParamSpread, ...
    payload: Payload | None = None
    x1_spread: tuple | None = None
    x2_spread: tuple | None = None
    initial_distribution: str = "uniform"
    sinusoid: Sinusoid | None = None
    noise: Noise | None = None
    step: Step | None = None
    x1_std: tuple | None = None
    x2_std: tuple | None = None

    @property
    def has_measurement_noise(self) -> bool:
        """Whether the loop needs a measurement stage (:func:`noisy_measurement`)."""
        return any(v is not None and any(x > 0 for x in v) for v in (self.x1_std, self.x2_std))


# -- the sampled pytrees ------------------------------------------------------------------------
class DisturbanceParams(NamedTuple):
    """``d(t) = Σ_j a_j sin(ω_j t + φ_j) + h·[t >= t_on]``, (n,) torques (one realization)."""

    amplitude: Array  # (K, n)
    omega: Array  # (K, n) rad/s
    phase: Array  # (K, n) rad
    step_height: Array  # (n,)
    step_time: Array  # ()


class MeasurementParams(NamedTuple):
    """White measurement noise ``y = x + σ ⊙ N(0, 1)``, fresh at every sample."""

    key: Array  # () PRNG key of the realization
    x1_std: Array  # (n,)
    x2_std: Array  # (n,)


class Realizations(NamedTuple):
    """A batch of realizations; every leaf has a leading axis ``B``.

    Row ``b`` (``jax.tree.map(lambda v: v[b], r)``) is one realization whose fields are the
    arguments of :meth:`ClosedLoop.rollout`: ``(true_params, model_params, x0,
    disturbance_params, measurement_params)``.
    """

    true_params: Any  # scenario params pytree, leaves (B, ...)
    model_params: Any  # leaves (B, ...)
    x0: PlantState  # x1, x2: (B, n)
    disturbance_params: DisturbanceParams  # (B, K, n), (B, n), (B,)
    measurement_params: MeasurementParams  # key (B,), stds (B, n)

    @property
    def num(self) -> int:
        return int(self.x0.x1.shape[0])


def disturbance_torque(params: DisturbanceParams, t: Array) -> Array:
    """The sampled disturbance at time ``t``: (n,); pass as ``ClosedLoop(disturbance=...)``.

    >>> import jax.numpy as jnp
    >>> p = DisturbanceParams(jnp.ones((1, 2)), jnp.ones((1, 2)), jnp.zeros((1, 2)),
    ...                       jnp.asarray([0.5, 0.0]), jnp.asarray(1.0))
    >>> disturbance_torque(p, jnp.asarray(2.0)).round(4).tolist()
    [1.4093, 0.9093]
    """
    on = (t >= params.step_time).astype(params.step_height.dtype)
    d = params.step_height * on
    if params.amplitude.shape[0]:
        d = d + jnp.sum(params.amplitude * sin(params.omega * t + params.phase), axis=0)
    return d


def noisy_measurement(params: MeasurementParams, x: PlantState, k: Array) -> PlantState:
    """``y_k = x(t_k) + σ ⊙ ξ_k``, ``ξ_k ~ N(0, I)`` from ``fold_in(key, k)``.

    Pass as ``ClosedLoop(measurement=noisy_measurement)``.
    """
    xi = jax.random.normal(jax.random.fold_in(params.key, k), (2,) + x.x1.shape, x.x1.dtype)
    return PlantState(x.x1 + params.x1_std * xi[0], x.x2 + params.x2_std * xi[1])


# -- sampling -------------------------------------------------------------------------------
def _xi(key, shape, distribution, dtype):
    if distribution == "uniform":
        return jax.random.uniform(key, shape, dtype, -1.0, 1.0)
    return jax.random.truncated_normal(key, -3.0, 3.0, shape, dtype)


def _perturb(params, spreads: tuple, key, num: int):
    """Batch ``num`` copies of ``params`` with multiplicative spreads applied."""
    batched = jax.tree.map(lambda v: jnp.broadcast_to(v, (num,) + jnp.shape(v)), params)
    keys = jax.random.split(key, max(len(spreads), 1))
    out = {}
    for sp, k in zip(spreads, keys, strict=False):
        v = getattr(batched, sp.field)
        shape = v.shape if sp.independent else (num,) + (1,) * (v.ndim - 1)
        out[sp.field] = v * (1.0 + sp.spread * _xi(k, shape, sp.distribution, v.dtype))
    return batched._replace(**out)


def _arr(v, n, dtype):
    return jnp.zeros((n,), dtype) if v is None else jnp.asarray(v, dtype)


def sample_realizations(uncertainty: Uncertainty, key: Array, num: int, scenario) -> Realizations:
    """Draw ``num`` realizations of ``scenario`` under ``uncertainty``.

    Args:
        uncertainty: the description (see :func:`default_uncertainty`, :func:`load_uncertainty`).
        key: a JAX PRNG key; the same key gives bit-identical realizations.
        num: batch size ``B``.
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario` (nominal params and ``x0``).

    Returns:
        :class:`Realizations` with leading axis ``B`` on every leaf.

    >>> import jax
    >>> from vntsmc_jax import get_scenario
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
    u = uncertainty
    n = scenario.plant.n
    dtype = jnp.asarray(scenario.x0.x1).dtype
    (k_true, k_model, k_pay, k_x0, k_sin, k_noise, k_step, k_meas) = jax.random.split(key, 8)
    true_params = _perturb(scenario.true_params, u.true_params, k_true, num)
    if u.payload is not None:
        mass = jax.random.uniform(k_pay, (num,), dtype, 0.0, u.payload.mass)
        true_params = scenario.payload(true_params, mass, u.payload, scenario.true_params)
    model_params = _perturb(scenario.model_params, u.model_params, k_model, num)

    kx1, kx2 = jax.random.split(k_x0)
    x1 = jnp.broadcast_to(jnp.asarray(scenario.x0.x1, dtype), (num, n))
    x2 = jnp.broadcast_to(jnp.asarray(scenario.x0.x2, dtype), (num, n))
    if u.x1_spread is not None:
        x1 = x1 + _arr(u.x1_spread, n, dtype)[None] * _xi(
            kx1, (num, n), u.initial_distribution, dtype)
    if u.x2_spread is not None:
        x2 = x2 + _arr(u.x2_spread, n, dtype)[None] * _xi(
            kx2, (num, n), u.initial_distribution, dtype)

    amps, omegas, phases = [], [], []
    if u.sinusoid is not None:
        s = u.sinusoid
        ka, kf, kp = jax.random.split(k_sin, 3)
        shape = (num, s.components, n)
        scale = _arr(s.amplitude, n, dtype)[None, None]
        amps.append(scale * jax.random.uniform(ka, shape, dtype))
        f = jax.random.uniform(kf, shape, dtype, s.frequency[0], s.frequency[1])
        omegas.append(2.0 * math.pi * f)
        phases.append(jax.random.uniform(kp, shape, dtype, 0.0, 2.0 * math.pi))
    if u.noise is not None:
        s = u.noise
        kf, kp = jax.random.split(k_noise)
        shape = (num, s.components, n)
        amps.append(jnp.broadcast_to(
            _arr(s.std, n, dtype)[None, None] * math.sqrt(2.0 / s.components), shape))
        omegas.append(2.0 * math.pi * jax.random.uniform(kf, shape, dtype, 0.0, s.cutoff))
        # cos(θ) = sin(θ + π/2): the random phase makes the offset immaterial.
        phases.append(jax.random.uniform(kp, shape, dtype, 0.0, 2.0 * math.pi))
    if amps:
        dist = [jnp.concatenate(v, axis=1) for v in (amps, omegas, phases)]
    else:
        dist = [jnp.zeros((num, 0, n), dtype)] * 3
    if u.step is not None:
        kh, kt = jax.random.split(k_step)
        h = _arr(u.step.height, n, dtype)[None] * jax.random.uniform(
            kh, (num, n), dtype, -1.0, 1.0)
        t_on = jax.random.uniform(kt, (num,), dtype, u.step.time[0], u.step.time[1])
    else:
        h, t_on = jnp.zeros((num, n), dtype), jnp.full((num,), jnp.inf, dtype)
    disturbance = DisturbanceParams(*dist, h, t_on)

    meas = MeasurementParams(
        jax.random.split(k_meas, num),
        jnp.broadcast_to(_arr(u.x1_std, n, dtype), (num, n)),
        jnp.broadcast_to(_arr(u.x2_std, n, dtype), (num, n)),
    )
    return Realizations(true_params, model_params, PlantState(x1, x2), disturbance, meas)


def nominal_realizations(scenario, num: int = 1) -> Realizations:
    """``num`` copies of the scenario's nominal case (no uncertainty)."""
    return sample_realizations(Uncertainty(), jax.random.key(0), num, scenario)


# -- defaults ---------------------------------------------------------------------------------
def default_uncertainty(scenario) -> Uncertainty:
    """The documented default uncertainty model of a scenario: its ``uncertainty`` field.

    A scenario without one gets ±10 % uniform on every true-params field and ±0.05 on
    ``x1``, no disturbance.  The arm's and the spacecraft's defaults are documented where
    they are defined (:data:`vntsmc_jax.paper.UNCERTAINTY`,
    :data:`vntsmc_jax.plants.spacecraft.UNCERTAINTY`).

    >>> from vntsmc_jax import get_scenario
    >>> default_uncertainty(get_scenario("arm")).payload.mass
    0.2
    """
    if getattr(scenario, "uncertainty", None) is not None:
        return scenario.uncertainty
    fields = getattr(scenario.true_params, "_fields", ())
    n = scenario.plant.n
    return Uncertainty(
        true_params=tuple(ParamSpread(f, 0.1) for f in fields),
        x1_spread=(0.05,) * n,
    )



# -- validation and files ---------------------------------------------------------------------
def _vector(v, n: int, where: str, *, positive: bool = False) -> tuple:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full((n,), float(a))
    if a.shape != (n,):
        raise UncertaintyError(f"{where}: expected a number or a list of {n}, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise UncertaintyError(f"{where}: values must be finite, got {v!r}")
    if np.any(a < 0) or (positive and np.any(a <= 0)):
        raise UncertaintyError(f"{where}: values must be {'>' if positive else '>='} 0, got {v!r}")
    return tuple(float(x) for x in a)


def _number(v, where: str, *, low: float = 0.0, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UncertaintyError(f"{where}: expected a finite number, got {v!r}")
    if v < low or (strict and v == low):
        raise UncertaintyError(f"{where}: must be {'>' if strict else '>='} {low}, got {v!r}")
    return float(v)


def _check_spread(sp: ParamSpread, params, where: str) -> None:
    fields = getattr(params, "_fields", ())
    if sp.field not in fields:
        raise UncertaintyError(f"{where}: unknown parameter {sp.field!r}; choose from {fields}")
    if sp.distribution not in DISTRIBUTIONS:
        raise UncertaintyError(
            f"{where}.{sp.field}: distribution must be one of {DISTRIBUTIONS}, "
            f"got {sp.distribution!r}")
    _number(sp.spread, f"{where}.{sp.field}.spread")
    limit = 1.0 if sp.distribution == "uniform" else 1.0 / 3.0
    if sp.spread >= limit:
        raise UncertaintyError(
            f"{where}.{sp.field}: spread {sp.spread} would allow a non-positive factor "
            f"(need < {limit:.4g} for {sp.distribution})")


def validate_uncertainty(u: Uncertainty, scenario) -> None:
    """Raise :class:`UncertaintyError` if ``u`` does not fit ``scenario``."""
    if not isinstance(u, Uncertainty):
        raise UncertaintyError(f"expected an Uncertainty, got {type(u).__name__}")
    n = scenario.plant.n
    for group, params in (("true_params", scenario.true_params),
                          ("model_params", scenario.model_params)):
        for sp in getattr(u, group):
            _check_spread(sp, params, group)
    if u.payload is not None:
        if getattr(scenario, "payload", None) is None:
            raise UncertaintyError(
                f"payload: scenario {scenario.name!r} has no payload model (the arm has one)")
        _number(u.payload.mass, "payload.mass")
    if u.initial_distribution not in DISTRIBUTIONS:
        raise UncertaintyError(f"initial_state.distribution must be one of {DISTRIBUTIONS}")
    for name in ("x1_spread", "x2_spread", "x1_std", "x2_std"):
        if getattr(u, name) is not None:
            _vector(getattr(u, name), n, name)
    if u.sinusoid is not None:
        _vector(u.sinusoid.amplitude, n, "disturbance.sinusoid.amplitude")
        _range(u.sinusoid.frequency, "disturbance.sinusoid.frequency")
    if u.noise is not None:
        _vector(u.noise.std, n, "disturbance.noise.std")
        _number(u.noise.cutoff, "disturbance.noise.cutoff", strict=True)
    if u.step is not None:
        _vector(u.step.height, n, "disturbance.step.height")
        _range(u.step.time, "disturbance.step.time")


def _range(pair, name: str) -> None:
    lo, hi = pair
    if not (0 <= lo <= hi and math.isfinite(hi)):
        raise UncertaintyError(f"{name} must be [lo, hi] with 0 <= lo <= hi, got {list(pair)}")


def _keys(d, allowed: set, where: str) -> dict:
    if not isinstance(d, dict):
        raise UncertaintyError(f"{where}: expected a table/object, got {type(d).__name__}")
    unknown = set(d) - allowed
    if unknown:
        raise UncertaintyError(
            f"{where}: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}")
    return d


def _pair(v, where: str) -> tuple:
    if not (isinstance(v, list | tuple) and len(v) == 2):
        raise UncertaintyError(f"{where}: expected [low, high], got {v!r}")
    return (_number(v[0], where), _number(v[1], where))


def _int(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise UncertaintyError(f"{where}: expected a positive integer, got {v!r}")
    return v


def _spreads(d, where: str) -> tuple:
    out = []
    for name, v in _keys(d, set(d), where).items():
        if isinstance(v, dict):
            v = _keys(v, {"spread", "distribution", "independent"}, f"{where}.{name}")
            if "spread" not in v:
                raise UncertaintyError(f"{where}.{name}: missing 'spread'")
            out.append(ParamSpread(name, _number(v["spread"], f"{where}.{name}.spread"),
                                   v.get("distribution", "uniform"),
                                   bool(v.get("independent", False))))
        else:
            out.append(ParamSpread(name, _number(v, f"{where}.{name}")))
    return tuple(out)


def uncertainty_from_dict(d: dict, scenario) -> Uncertainty:
    """Parse the file format (see module docs) into a validated :class:`Uncertainty`.

    >>> from vntsmc_jax import get_scenario
    >>> u = uncertainty_from_dict({"true_params": {"k4": 0.2}}, get_scenario("arm"))
    >>> u.true_params
    (ParamSpread(field='k4', spread=0.2, distribution='uniform', independent=False),)
    """
    n = scenario.plant.n
    d = _keys(d, {"true_params", "model_params", "payload", "initial_state", "disturbance",
                  "measurement_noise"}, "uncertainty")
    kw: dict = {}
    for group in ("true_params", "model_params"):
        if group in d:
            kw[group] = _spreads(d[group], group)
    if "payload" in d:
        p = _keys(d["payload"], {"mass", "l1", "l2", "g"}, "payload")
        if "mass" not in p:
            raise UncertaintyError("payload: missing 'mass'")
        kw["payload"] = Payload(
            _number(p["mass"], "payload.mass"),
            *(None if p.get(k) is None else _number(p[k], f"payload.{k}", strict=True)
              for k in ("l1", "l2")),
            _number(p.get("g", GRAVITY), "payload.g"))
    if "initial_state" in d:
        s = _keys(d["initial_state"], {"x1_spread", "x2_spread", "distribution"}, "initial_state")
        for k in ("x1_spread", "x2_spread"):
            if k in s:
                kw[k] = _vector(s[k], n, f"initial_state.{k}")
        kw["initial_distribution"] = s.get("distribution", "uniform")
    if "disturbance" in d:
        dist = _keys(d["disturbance"], {"sinusoid", "noise", "step"}, "disturbance")
        if "sinusoid" in dist:
            s = _keys(dist["sinusoid"], {"amplitude", "frequency", "components"},
                      "disturbance.sinusoid")
            kw["sinusoid"] = Sinusoid(
                _vector(s.get("amplitude", 0.0), n, "disturbance.sinusoid.amplitude"),
                _pair(s.get("frequency", [0.5, 5.0]), "disturbance.sinusoid.frequency"),
                _int(s.get("components", 1), "disturbance.sinusoid.components"))
        if "noise" in dist:
            s = _keys(dist["noise"], {"std", "cutoff", "components"}, "disturbance.noise")
            kw["noise"] = Noise(
                _vector(s.get("std", 0.0), n, "disturbance.noise.std"),
                _number(s.get("cutoff", 20.0), "disturbance.noise.cutoff", strict=True),
                _int(s.get("components", 8), "disturbance.noise.components"))
        if "step" in dist:
            s = _keys(dist["step"], {"height", "time"}, "disturbance.step")
            kw["step"] = Step(_vector(s.get("height", 0.0), n, "disturbance.step.height"),
                              _pair(s.get("time", [0.5, 3.0]), "disturbance.step.time"))
    if "measurement_noise" in d:
        s = _keys(d["measurement_noise"], {"x1_std", "x2_std"}, "measurement_noise")
        for k in ("x1_std", "x2_std"):
            if k in s:
                kw[k] = _vector(s[k], n, f"measurement_noise.{k}")
    u = Uncertainty(**kw)
    validate_uncertainty(u, scenario)
    return u


def load_uncertainty(path, scenario) -> Uncertainty:
    """Read a ``.toml`` or ``.json`` uncertainty file (see module docs); clear errors."""
    path = Path(path)
    text = path.read_text()
    try:
        if path.suffix.lower() == ".toml":
            d = tomllib.loads(text)
        elif path.suffix.lower() == ".json":
            d = json.loads(text)
        else:
            raise UncertaintyError(f"{path}: expected a .toml or .json file")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise UncertaintyError(f"{path}: cannot parse ({exc})") from exc
    try:
        return uncertainty_from_dict(d, scenario)
    except UncertaintyError as exc:
        raise UncertaintyError(f"{path}: {exc}") from exc
