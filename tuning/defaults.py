"""Defaults shared by the tuning jobs and their command line; plain constants (cheap to
import: the command line builds its ``--help`` from them without loading JAX)."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["GRAD_COST", "SPLIT_SIZES", "STRESS_FACTOR", "TUNING_DEFAULTS", "SplitSizes",
           "TuningDefaults", "tuning_defaults"]

#: Evaluation units of one candidate scored with its gradient (a forward candidate costs 1).
#: ``vntsmc bench`` reports the measured ratio as ``grad_over_forward``.
GRAD_COST = 5.0

#: Default inflation of every spread for the stress set.
STRESS_FACTOR = 1.5


class SplitSizes(NamedTuple):
    """Realizations per split; the defaults are every job's (``vntsmc tune``,
    ``vntsmc tune-compare``, :func:`tuning.run.setup`)."""

    train: int = 16
    validate: int = 64
    test: int = 64
    stress: int = 64


#: The default sizes of the four splits.
SPLIT_SIZES = SplitSizes()


class TuningDefaults(NamedTuple):
    """Horizons of a tuning job [s]."""

    train_horizon: float
    validate_horizon: float
    settle_time: float  # start of the objective's tracking window


#: The tuning horizons of a scenario, by its name, where they are not
#: :func:`tuning_defaults`' rule: the paper's arm trains on 2 s and validates on 4 s (two
#: periods of its reference), its transient over in about 0.5 s.  Add an entry for a
#: scenario of your own, or give the horizons in the tuning config.
TUNING_DEFAULTS: dict[str, TuningDefaults] = {
    "arm": TuningDefaults(train_horizon=2.0, validate_horizon=4.0, settle_time=0.5),
}


def tuning_defaults(scenario) -> TuningDefaults:
    """The tuning horizons of ``scenario``: its entry in :data:`TUNING_DEFAULTS`, else half
    its horizon for training and validation and a tenth of it as settle time (the
    spacecraft: 15 s, 15 s and 3 s of its 30 s; its attitude settles in about 10 s).

    >>> from types import SimpleNamespace
    >>> tuning_defaults(SimpleNamespace(name="arm", horizon=6.0))
    TuningDefaults(train_horizon=2.0, validate_horizon=4.0, settle_time=0.5)
    >>> tuning_defaults(SimpleNamespace(name="mine", horizon=30.0))
    TuningDefaults(train_horizon=15.0, validate_horizon=15.0, settle_time=3.0)
    """
    if scenario.name in TUNING_DEFAULTS:
        return TuningDefaults(*(float(v) for v in TUNING_DEFAULTS[scenario.name]))
    T = float(scenario.horizon)
    return TuningDefaults(T / 2, T / 2, T / 10)
