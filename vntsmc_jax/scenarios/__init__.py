"""Scenarios, the physics of a system to control, and their registry (the CLI's ``--plant``).

:mod:`~vntsmc_jax.scenarios.base` holds :class:`Scenario`; :mod:`~vntsmc_jax.scenarios.arm`
builds ``get_scenario("arm")``, the paper's 2-DOF arm, and
:mod:`~vntsmc_jax.scenarios.spacecraft` ``get_scenario("spacecraft")``, a rigid
spacecraft.  Add your own with :func:`register_scenario`; the built-in ones are listed
here, explicitly (no registration by import side effect).

>>> from vntsmc_jax.scenarios import get_scenario
>>> sc = get_scenario("arm")
>>> sorted(sc.gains)
['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3']
>>> sc.preset("ntsmc"), get_scenario("spacecraft").preset("ntsmc")
('NTSMC2', 'NTSMC')
"""

from __future__ import annotations

from collections.abc import Callable

from . import arm as _arm
from .base import Scenario as Scenario
from .spacecraft import spacecraft_scenario as _spacecraft

__all__ = ["SCENARIOS", "Scenario", "get_scenario", "register_scenario"]

#: name -> factory of the scenario.
SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "arm": lambda: _arm.SCENARIO,
    "spacecraft": _spacecraft,
}


def register_scenario(name: str, factory: Callable[[], Scenario]) -> None:
    """Make ``get_scenario(name)`` return ``factory()``."""
    if not callable(factory):
        raise TypeError(f"register_scenario({name!r}, ...) needs a factory function")
    SCENARIOS[name] = factory


def get_scenario(name: str = "arm") -> Scenario:
    """The registered scenario ``name`` (``"arm"``: the paper's study)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown plant/scenario {name!r}; choose from {sorted(SCENARIOS)}")
    return SCENARIOS[name]()
