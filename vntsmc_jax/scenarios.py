"""The registry of named scenarios (the CLI's ``--plant``).

``get_scenario("arm")`` is the paper's 2-DOF study, ``get_scenario("spacecraft")`` a
rigid spacecraft.  Add your own with :func:`register_scenario`; the built-in ones are
listed here, explicitly (no registration by import side effect).

>>> from vntsmc_jax.scenarios import get_scenario
>>> sc = get_scenario("arm")
>>> sorted(sc.gains)
['AVNTSMC', 'NTSMC1', 'NTSMC2', 'NTSMC3']
>>> sc.preset("ntsmc"), get_scenario("spacecraft").preset("ntsmc")
('NTSMC2', 'NTSMC')
"""

from __future__ import annotations

from collections.abc import Callable

from . import paper as _paper
from ._scenario import Scenario as Scenario
from ._scenario import TuningDefaults as TuningDefaults
from .plants.spacecraft import spacecraft_scenario as _spacecraft

__all__ = ["SCENARIOS", "Scenario", "TuningDefaults", "get_scenario", "register_scenario"]

#: name -> factory of the scenario.
SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "arm": lambda: _paper.SCENARIO,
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
