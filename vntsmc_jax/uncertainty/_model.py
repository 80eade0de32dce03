"""The static description of an uncertainty model and the sampled pytrees it produces.

An :class:`Uncertainty` is hashable (tuples and floats only), so it can be a static
argument of ``jit``; a :class:`Realizations` is the batch of arrays that
:func:`~vntsmc_jax.uncertainty.sample_realizations` draws from it.

>>> u = Uncertainty(true_params=(ParamSpread("k4", 0.2),), x1_std=(1e-4, 1e-4))
>>> u.has_measurement_noise, hash(u) == hash(Uncertainty(*u))
(True, True)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

from .._plant import PlantState

__all__ = [
    "DISTRIBUTIONS",
    "GRAVITY",
    "DisturbanceParams",
    "MeasurementParams",
    "Noise",
    "ParamSpread",
    "Payload",
    "Realizations",
    "Sinusoid",
    "Step",
    "Uncertainty",
    "UncertaintyError",
    "default_uncertainty",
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
    """What varies across realizations (see the package docs).  All fields are static.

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


# -- defaults ---------------------------------------------------------------------------------
def default_uncertainty(scenario) -> Uncertainty:
    """The documented default uncertainty model of a scenario: its ``uncertainty`` field.

    A scenario without one gets ±10 % uniform on every true-params field and ±0.05 on
    ``x1``, no disturbance.  The arm's and the spacecraft's defaults are documented where
    they are defined (:data:`vntsmc_jax.paper.UNCERTAINTY`,
    :data:`vntsmc_jax.plants.spacecraft.UNCERTAINTY`).

    Args:
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario`.

    Returns:
        An :class:`Uncertainty` (static).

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
