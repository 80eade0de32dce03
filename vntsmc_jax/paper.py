"""The paper's 2-DOF study, section 4 (SPEC 6): plant, reference, initial state, gains.

>>> from vntsmc_jax import paper
>>> sorted(paper.GAINS)
['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3']
"""

from __future__ import annotations

import jax.numpy as jnp

from ._controllers import controller_for as _controller_for
from ._gains import avntsmc_gains, ntsmc_gains
from ._plant import PlantState
from ._reference import sinusoid
from ._rollout import ClosedLoop
from .plants.arm2dof import PAPER_MODEL_PARAMS, PAPER_TRUE_PARAMS, two_link_arm

__all__ = [
    "CONTROLLERS",
    "SCENARIO",
    "GAINS",
    "MODEL_PARAMS",
    "SAMPLING_PERIOD",
    "SATURATION",
    "TRUE_PARAMS",
    "X0",
    "arguments",
    "closed_loop",
    "controller_for",
    "reference",
]

#: Sampling period Ts (s).
SAMPLING_PERIOD = 5e-4
#: Torque limit on each joint (N·m).
SATURATION = 80.0
TRUE_PARAMS = PAPER_TRUE_PARAMS
MODEL_PARAMS = PAPER_MODEL_PARAMS
#: Initial state (52): q0 = [0.5, 0.5], q0' = [2.2, 0].
X0 = PlantState(jnp.asarray([0.5, 0.5]), jnp.asarray([2.2, 0.0]))

_common = dict(p=9, q=5, lam=1.0, varsigma=1e-3, n=2)
#: The four controllers of the study: (53)-(56).
GAINS = {
    "NTSMC1": ntsmc_gains(b1=0.8, b2=1.8, b3=0.09, **_common),
    "NTSMC2": ntsmc_gains(b1=2.4, b2=5.4, b3=0.27, **_common),
    "NTSMC3": ntsmc_gains(b1=7.2, b2=16.2, b3=0.8, **_common),
    "AVNTSMC": avntsmc_gains(
        d1=[10.0, 1.8], d2=[17.0, 2.0], d3=[1e-3, 1e-3],
        b1_0=[1.0, 0.1], b2_0=[1.0, 0.1], b3_0=[0.1, 0.1], **_common,
    ),
}
CONTROLLERS = tuple(GAINS)


def reference(t):
    """The desired trajectory (52): ``q_d = [sin πt, sin πt]``."""
    return sinusoid(jnp.ones(2), jnp.pi * jnp.ones(2))(t)


def controller_for(gains, plant=None, **options):
    """The controller matching a gains pytree (NTSMC or AVNTSMC) on ``plant``."""
    return _controller_for(gains, two_link_arm() if plant is None else plant, **options)


def closed_loop(name_or_gains="AVNTSMC", *, horizon=6.0, coriolis="paper", norm="2",
                coriolis_velocity="measured", **config) -> ClosedLoop:
    """The paper's closed loop for one of its controllers (or for given gains).

    Args:
        name_or_gains: ``"NTSMC1"`` ... ``"AVNTSMC"``, or a gains pytree.
        horizon: seconds.
        coriolis, norm, coriolis_velocity: the SPEC options (defaults as SPEC).
        **config: further :class:`~vntsmc_jax.ClosedLoop` options (integrator, substeps, ...).
    """
    gains = GAINS[name_or_gains] if isinstance(name_or_gains, str) else name_or_gains
    plant = two_link_arm(coriolis)
    ctrl = controller_for(gains, plant, norm=norm, coriolis_velocity=coriolis_velocity)
    config.setdefault("sampling_period", SAMPLING_PERIOD)
    config.setdefault("saturation", SATURATION)
    return ClosedLoop(plant, ctrl, reference, horizon=horizon, **config)


def arguments(name_or_gains="AVNTSMC"):
    """``(gains, true_params, model_params, x0)`` of the paper's study."""
    gains = GAINS[name_or_gains] if isinstance(name_or_gains, str) else name_or_gains
    return gains, TRUE_PARAMS, MODEL_PARAMS, X0


def _scenario():
    from .scenarios import Scenario

    return Scenario(
        name="arm",
        plant=two_link_arm(),
        true_params=TRUE_PARAMS,
        model_params=MODEL_PARAMS,
        x0=X0,
        reference=reference,
        saturation=SATURATION,
        sampling_period=SAMPLING_PERIOD,
        horizon=6.0,
        gains=dict(GAINS),
        default_controller="AVNTSMC",
        description="the paper's 2-DOF manipulator (48), k4 model error, ±80 N·m, Ts = 0.5 ms",
    )


#: The paper's study as a :class:`~vntsmc_jax.scenarios.Scenario`.
SCENARIO = _scenario()
