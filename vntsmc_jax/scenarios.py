"""Named scenarios: a plant with its parameters, reference, initial state, limits and gains.

A :class:`Scenario` bundles everything a study, a tuning run or the CLI needs
to know about one system.  ``get_scenario("arm")`` is the paper's 2-DOF study.
Register more with :func:`register_scenario`; the CLI's ``--plant`` option
lists :data:`SCENARIOS`.

>>> from vntsmc_jax.scenarios import get_scenario
>>> sc = get_scenario("arm")
>>> sorted(sc.gains)
['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3']
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from ._controllers import controller_for
from ._plant import Plant, PlantState
from ._rollout import ClosedLoop

__all__ = ["SCENARIOS", "Scenario", "get_scenario", "register_scenario"]


class Scenario(NamedTuple):
    """One system to control, with the defaults its users expect.

    Attributes:
        name: registry key (``--plant`` value).
        plant: the plant structure.
        true_params: parameters of the simulated world.
        model_params: parameters the controller believes.
        x0: initial state.
        reference: ``t -> ReferenceSample``.
        saturation: input limit (scalar or (n,)), or ``None``.
        sampling_period: seconds.
        horizon: default simulated time, seconds.
        gains: named controllers' gains (e.g. the paper's ``"NTSMC1"`` ... ``"AVNTSMC"``).
        default_controller: key of ``gains`` used when none is named.
        description: one line for reports and ``--help``.
    """

    name: str
    plant: Plant
    true_params: Any
    model_params: Any
    x0: PlantState
    reference: Callable
    saturation: Any
    sampling_period: float
    horizon: float
    gains: dict
    default_controller: str
    description: str = ""

    def controller(self, gains, **options):
        """The controller (NTSMC or AVNTSMC) matching ``gains`` on this plant."""
        return controller_for(gains, self.plant, **options)

    def closed_loop(self, gains=None, *, horizon=None, plant=None, controller_options=None,
                    **config) -> ClosedLoop:
        """A :class:`ClosedLoop` for ``gains`` (a name in :attr:`gains`, a pytree, or the default).

        ``plant`` replaces the scenario's plant structure (e.g. another Coriolis
        form); ``controller_options`` go to :func:`ntsmc`/:func:`avntsmc`;
        ``config`` to :class:`ClosedLoop`.
        """
        gains = self.resolve_gains(gains)
        plant = self.plant if plant is None else plant
        ctrl = controller_for(gains, plant, **(controller_options or {}))
        config.setdefault("sampling_period", self.sampling_period)
        config.setdefault("saturation", self.saturation)
        horizon = self.horizon if horizon is None and "num_steps" not in config else horizon
        return ClosedLoop(plant, ctrl, self.reference, horizon=horizon, **config)

    def resolve_gains(self, gains=None):
        """Gains by name (``None``: the default controller) or passed through."""
        if gains is None:
            gains = self.default_controller
        if isinstance(gains, str):
            if gains not in self.gains:
                raise ValueError(
                    f"scenario {self.name!r} has no controller {gains!r}; choose from {sorted(self.gains)}"
                )
            return self.gains[gains]
        return gains

    def arguments(self, gains=None):
        """``(gains, true_params, model_params, x0)`` for :meth:`ClosedLoop.__call__`."""
        return self.resolve_gains(gains), self.true_params, self.model_params, self.x0


SCENARIOS: dict[str, Callable[[], Scenario]] = {}


def register_scenario(name: str, factory: Callable[[], Scenario]) -> None:
    """Make ``get_scenario(name)`` return ``factory()``."""
    SCENARIOS[name] = factory


def get_scenario(name: str = "arm") -> Scenario:
    """The registered scenario ``name`` (``"arm"``: the paper's study)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown plant/scenario {name!r}; choose from {sorted(SCENARIOS)}")
    return SCENARIOS[name]()


def _arm() -> Scenario:
    from . import paper

    return paper.SCENARIO


register_scenario("arm", _arm)
