"""The paper's 2-DOF study, section 4: its arm, controllers and closed loops.

``docs/equations.md`` §6.  The plant, parameters, reference, initial state, limits and the
four controllers (53)-(56) are the ``"arm"`` scenario's (:mod:`vntsmc_jax.scenarios.arm`,
re-exported here); :func:`closed_loop`, :func:`arguments` and :func:`controller_for` are
its :class:`~vntsmc_jax.scenarios.Scenario` methods with the paper's options by name.

The array constants (:data:`TRUE_PARAMS`, :data:`MODEL_PARAMS`, :data:`X0`, :data:`GAINS`,
:data:`SCENARIO`) are built on first use, in the precision JAX runs in at that moment
(float64 while ``jax_enable_x64`` is on), and cached per precision: importing the library
builds no array and starts no JAX backend.

>>> from vntsmc_jax import paper
>>> sorted(paper.GAINS)
['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3']
"""

from __future__ import annotations

from ._lazy import LazyConstants
from ._rollout import ClosedLoop
from .plants import arm2dof as _arm2dof
from .plants.arm2dof import two_link_arm
from .scenarios import arm as _arm
from .scenarios.arm import CONTROLLERS, SAMPLING_PERIOD, SATURATION, UNCERTAINTY, reference

__all__ = [
    "CONTROLLERS",
    "SCENARIO",  # noqa: F822 (lazy: module __getattr__)
    "GAINS",  # noqa: F822 (lazy: module __getattr__)
    "MODEL_PARAMS",  # noqa: F822 (lazy: module __getattr__)
    "SAMPLING_PERIOD",
    "SATURATION",
    "TRUE_PARAMS",  # noqa: F822 (lazy: module __getattr__)
    "UNCERTAINTY",
    "X0",  # noqa: F822 (lazy: module __getattr__)
    "arguments",
    "closed_loop",
    "controller_for",
    "reference",
]

#: The lazy constants: the arm scenario's, and (as before) the arm plant's paper params.
_CONSTANTS = LazyConstants(__name__, {
    **{name: lambda name=name: _arm.constant(name) for name in _arm.BUILDERS},
    "PAPER_TRUE_PARAMS": lambda: _arm2dof.PAPER_TRUE_PARAMS,
    "PAPER_MODEL_PARAMS": lambda: _arm2dof.PAPER_MODEL_PARAMS,
})


def _scenario():
    return _arm.constant("SCENARIO")


def controller_for(gains, plant=None, **options):
    """The controller matching a gains pytree (NTSMC or AVNTSMC) on ``plant`` (default the
    paper's arm): :meth:`Scenario.controller <vntsmc_jax.scenarios.Scenario.controller>`."""
    return _scenario().controller(gains, plant=plant, **options)


def closed_loop(name_or_gains="AVNTSMC", *, horizon=6.0, coriolis="paper", norm="2",
                coriolis_velocity="measured", **config) -> ClosedLoop:
    """The paper's closed loop for one of its controllers (or for given gains):
    :meth:`Scenario.closed_loop <vntsmc_jax.scenarios.Scenario.closed_loop>` of the arm.

    Args:
        name_or_gains: ``"NTSMC1"`` ... ``"AVNTSMC"``, or a gains pytree.
        horizon: seconds.
        coriolis, norm, coriolis_velocity: the options of ``docs/equations.md`` §4, §6
            (defaults as there).
        **config: further :class:`~vntsmc_jax.ClosedLoop` options (integrator, substeps, ...).
    """
    return _scenario().closed_loop(
        name_or_gains, horizon=horizon, plant=two_link_arm(coriolis),
        controller_options={"norm": norm, "coriolis_velocity": coriolis_velocity}, **config)


def arguments(name_or_gains="AVNTSMC"):
    """``(gains, true_params, model_params, x0)`` of the paper's study:
    :meth:`Scenario.arguments <vntsmc_jax.scenarios.Scenario.arguments>` of the arm."""
    return _scenario().arguments(name_or_gains)


# PEP 562: ``paper.X0`` and the other array constants are built on first use.
__getattr__ = _CONSTANTS.getattr


def __dir__():
    return _CONSTANTS.dir(globals())
