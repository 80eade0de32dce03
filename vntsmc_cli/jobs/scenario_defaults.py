"""What the jobs do with each scenario, by its name: a study's horizon and settle time, the
y-range of the tuning report's error figures.  Plain constants (no JAX).

The scenarios themselves (:mod:`vntsmc_jax.scenarios`) hold only their physics; the
tuning horizons are the tuning library's (:func:`tuning.defaults.tuning_defaults`).  A
scenario of your own without an entry gets the rules below; add an entry to change them.

>>> from types import SimpleNamespace
>>> study_defaults(SimpleNamespace(name="arm", horizon=6.0))
(4.0, 1.5)
>>> study_defaults(SimpleNamespace(name="mine", horizon=30.0))
(30.0, 15.0)
>>> error_limit(SimpleNamespace(name="mine")) is None
True
"""

from __future__ import annotations

__all__ = ["ERROR_LIMITS", "STUDY_DEFAULTS", "error_limit", "study_defaults"]

#: ``(horizon, settle_time)`` [s] of ``vntsmc study``, where they are not the scenario's
#: horizon and half of it: the arm's transient is over in about 1.5 s, and 4 s show two
#: periods of its reference.
STUDY_DEFAULTS: dict[str, tuple[float, float]] = {
    "arm": (4.0, 1.5),
}

#: The y-range (±) of the tuning report's error figures, in the scenario's ``x1`` units.
ERROR_LIMITS: dict[str, float] = {
    "arm": 0.6,
    "spacecraft": 0.15,
}


def study_defaults(scenario) -> tuple[float, float]:
    """``(horizon, settle_time)`` of a study of ``scenario``: its :data:`STUDY_DEFAULTS`
    entry, else its horizon and half of it."""
    if scenario.name in STUDY_DEFAULTS:
        h, settle = STUDY_DEFAULTS[scenario.name]
        return float(h), float(settle)
    h = float(scenario.horizon)
    return h, h / 2


def error_limit(scenario) -> float | None:
    """The y-range of ``scenario``'s error figures (``None``: the data's own)."""
    return ERROR_LIMITS.get(scenario.name)
