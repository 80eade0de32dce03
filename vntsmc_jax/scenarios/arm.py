"""The ``"arm"`` scenario: the paper's 2-DOF manipulator, section 4.

Plant (48) with the paper's true parameters, the controller's model (k4 = 97), the
reference and initial state (52), ±80 N·m, ``Ts = 0.5 ms``, the four controllers of the
study (53)-(56) as its presets and the arm's default uncertainty model.
``docs/equations.md`` §6; :mod:`vntsmc_jax.paper` is the paper's study over it.

The array constants (:data:`TRUE_PARAMS`, :data:`MODEL_PARAMS`, :data:`X0`, :data:`GAINS`,
:data:`SCENARIO`) are built on first use, in the precision JAX runs in at that moment
(float64 while ``jax_enable_x64`` is on), and cached per precision: importing the library
builds no array and starts no JAX backend.

>>> from vntsmc_jax.scenarios import arm
>>> arm.SCENARIO.name, sorted(arm.GAINS)
('arm', ['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3'])
"""

from __future__ import annotations

import jax.numpy as jnp

from .._gains import avntsmc_gains, ntsmc_gains
from .._lazy import LazyConstants
from .._plant import PlantState
from .._reference import sinusoid
from ..plants import arm2dof as _arm
from ..plants.arm2dof import ArmParams, arm_payload, two_link_arm
from ..uncertainty import Noise, ParamSpread, Payload, Sinusoid, Uncertainty
from .base import Scenario

__all__ = [
    "CONTROLLERS",
    "GAINS",
    "MODEL_PARAMS",
    "SAMPLING_PERIOD",
    "SATURATION",
    "SCENARIO",
    "TRUE_PARAMS",
    "UNCERTAINTY",
    "X0",
    "reference",
]

#: Sampling period Ts (s).
SAMPLING_PERIOD = 5e-4
#: Torque limit on each joint (N·m).
SATURATION = 80.0

# The array constants below are declared only: each is built on first use by ``__getattr__``
# (see the end of this module).
#: The simulated arm (section 4): :data:`vntsmc_jax.plants.PAPER_TRUE_PARAMS`.
TRUE_PARAMS: ArmParams
#: What the controller believes, k4 = 97: :data:`vntsmc_jax.plants.PAPER_MODEL_PARAMS`.
MODEL_PARAMS: ArmParams
#: Initial state (52): q0 = [0.5, 0.5], q0' = [2.2, 0].
X0: PlantState
#: The four controllers of the study: (53)-(56), by name.
GAINS: dict
#: The arm as a :class:`~vntsmc_jax.scenarios.Scenario`.
SCENARIO: Scenario

_common = dict(p=9, q=5, lam=1.0, varsigma=1e-3, n=2)
#: The four controllers of the study, (53)-(56): the keys of :data:`GAINS`.
CONTROLLERS = ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC")


def _gains() -> dict:
    """The four controllers of the study: (53)-(56)."""
    return {
        "NTSMC1": ntsmc_gains(b1=0.8, b2=1.8, b3=0.09, **_common),
        "NTSMC2": ntsmc_gains(b1=2.4, b2=5.4, b3=0.27, **_common),
        "NTSMC3": ntsmc_gains(b1=7.2, b2=16.2, b3=0.8, **_common),
        "AVNTSMC": avntsmc_gains(
            d1=[10.0, 1.8], d2=[17.0, 2.0], d3=[1e-3, 1e-3],
            b1_0=[1.0, 0.1], b2_0=[1.0, 0.1], b3_0=[0.1, 0.1], **_common,
        ),
    }


def _x0() -> PlantState:
    """Initial state (52): q0 = [0.5, 0.5], q0' = [2.2, 0]."""
    return PlantState(jnp.asarray([0.5, 0.5]), jnp.asarray([2.2, 0.0]))


def reference(t):
    """The desired trajectory (52): ``q_d = [sin πt, sin πt]``."""
    return sinusoid(jnp.ones(2), jnp.pi * jnp.ones(2))(t)


#: The arm's default uncertainty model (``vntsmc study``, ``vntsmc tune``), starting from the
#: paper's true params, with the paper's k4 = 97 model error kept in the controller's model:
#: k1, k2, k3, k5 ±10 % and k4 ±20 % uniform (one factor each), a payload ``U(0, 0.2)`` kg on
#: link 2 (P1), initial angles ±0.1 rad and rates ±0.2 rad/s uniform, a sinusoidal
#: disturbance torque (amplitude ``U(0, [2, 1])`` N·m, 0.5-5 Hz), band-limited noise torque
#: (σ = [0.5, 0.2] N·m, 20 Hz), no measurement noise.
UNCERTAINTY = Uncertainty(
    true_params=(ParamSpread("k1", 0.1), ParamSpread("k2", 0.1), ParamSpread("k3", 0.1),
                 ParamSpread("k4", 0.2), ParamSpread("k5", 0.1)),
    payload=Payload(0.2),
    x1_spread=(0.1, 0.1),
    x2_spread=(0.2, 0.2),
    sinusoid=Sinusoid((2.0, 1.0), (0.5, 5.0), 1),
    noise=Noise((0.5, 0.2), 20.0, 8),
)


def _scenario() -> Scenario:
    return Scenario(
        name="arm",
        plant=two_link_arm(),
        true_params=constant("TRUE_PARAMS"),
        model_params=constant("MODEL_PARAMS"),
        x0=constant("X0"),
        reference=reference,
        saturation=SATURATION,
        sampling_period=SAMPLING_PERIOD,
        horizon=6.0,
        gains=dict(constant("GAINS")),
        default_controller="AVNTSMC",
        description="the paper's 2-DOF manipulator (48), k4 model error, ±80 N·m, Ts = 0.5 ms",
        # NTSMC2 is the paper's NTSMC that tracks at 0.5 ms (``vntsmc reproduce``).
        default_ntsmc="NTSMC2",
        default_avntsmc="AVNTSMC",
        uncertainty=UNCERTAINTY,
        payload=arm_payload,
        dof_names=("joint 1", "joint 2"),
        x1_unit="rad",
        u_unit="N·m",
        # An error above 0.5 rad after the settle time: the arm does not track (a joint
        # that spun round has not diverged, but it has lost the reference).
        lost_error=0.5,
    )


#: The lazy constants declared above, each built by its function on first use.
BUILDERS = {
    "TRUE_PARAMS": lambda: _arm.PAPER_TRUE_PARAMS,
    "MODEL_PARAMS": lambda: _arm.PAPER_MODEL_PARAMS,
    "X0": _x0,
    "GAINS": _gains,
    "SCENARIO": _scenario,
}


_CONSTANTS = LazyConstants(__name__, BUILDERS)


def constant(name: str):
    """The lazy constant ``name`` in the current precision, built on first use and cached."""
    return _CONSTANTS.get(name)


# PEP 562: ``arm.X0`` and the other array constants are built on first use.
__getattr__ = _CONSTANTS.getattr


def __dir__():
    return _CONSTANTS.dir(globals())
