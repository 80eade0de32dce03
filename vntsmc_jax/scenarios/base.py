"""What a scenario knows: a plant with its parameters, reference, limits and gains.

A :class:`Scenario` bundles the physics of one system to control, so that no consumer
tests ``scenario.name``: the plant and its true and model parameters, the reference and
initial state, the input limit and sampling period, the default uncertainty model, the
named gain presets and which of them is the default NTSMC and AVNTSMC, the names and units
of the degrees of freedom, and any scenario-specific physics of the uncertainty model (the
arm's payload).  What a job does with a scenario (a study's horizon, a tuning run's
horizons, a figure's range) is the job's to say, not the scenario's (the tuning horizons:
:func:`tuning.defaults.tuning_defaults`).  The registry lives in :mod:`vntsmc_jax.scenarios`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from .._controllers import controller_for
from .._plant import Plant, PlantState
from .._programs import program_key
from .._rollout import ClosedLoop

__all__ = ["Scenario"]


class Scenario(NamedTuple):
    """One system to control.

    Attributes:
        name: registry key (``--plant`` value).
        plant: the plant structure.
        true_params: parameters of the simulated world.
        model_params: parameters the controller believes.
        x0: initial state.
        reference: ``t -> ReferenceSample``.
        saturation: input limit (scalar or (n,)), or ``None``.
        sampling_period: seconds.
        horizon: default simulated time of a single run (reproduction), seconds.
        gains: named gain presets (e.g. the paper's ``"NTSMC1"`` ... ``"AVNTSMC"``).
        default_controller: key of ``gains`` used when none is named.
        description: one line for reports and ``--help``.
        default_ntsmc, default_avntsmc: keys of ``gains`` used when a consumer asks for
            "the" NTSMC or AVNTSMC of this scenario (``vntsmc tune --controller``).
        uncertainty: the default :class:`~vntsmc_jax.uncertainty.Uncertainty` (``None``:
            ±10 % on every true-params field and ±0.05 on ``x1``).
        payload: ``payload(params, mass, spec) -> params``, the physics of an uncertain
            payload of ``mass`` (spec: :class:`~vntsmc_jax.uncertainty.Payload`), or
            ``None`` when the scenario has none.
        dof_names: one label per degree of freedom (figures, reports).
        x1_unit, u_unit: units of ``x1`` and of the input.
        lost_error: tracking is **lost** when the error after the settle time exceeds
            this in some degree of freedom, in ``x1`` units (:func:`~vntsmc_jax.failures`;
            ``None``: never lost).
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
    default_ntsmc: str | None = None
    default_avntsmc: str | None = None
    uncertainty: Any = None
    payload: Callable | None = None
    dof_names: tuple = ()
    x1_unit: str = ""
    u_unit: str = ""
    lost_error: float | None = None

    # -- defaults derived from the fields -------------------------------------------------
    @property
    def n(self) -> int:
        """Degrees of freedom."""
        return self.plant.n

    def dof_labels(self) -> tuple[str, ...]:
        """``dof_names``, or ``("DOF 1", ...)``."""
        if self.dof_names:
            return tuple(self.dof_names)
        return tuple(f"DOF {i + 1}" for i in range(self.n))

    def lost_threshold(self) -> float | None:
        """:attr:`lost_error` as a float (``None``: tracking is never lost)."""
        return None if self.lost_error is None else float(self.lost_error)

    def preset(self, kind: str) -> str:
        """The name of the default ``"ntsmc"`` or ``"avntsmc"`` preset of this scenario.

        Falls back to the first preset of that kind in :attr:`gains`.
        """
        if kind not in ("ntsmc", "avntsmc"):
            raise ValueError(f"controller kind must be 'ntsmc' or 'avntsmc', got {kind!r}")
        named = self.default_ntsmc if kind == "ntsmc" else self.default_avntsmc
        if named is not None:
            return named
        for name, g in self.gains.items():
            if program_key(g) == (kind, None):  # constant gains of that law
                return name
        raise ValueError(f"scenario {self.name!r} has no {kind} gains preset; pass gains")

    # -- loops ----------------------------------------------------------------------------
    def controller(self, gains=None, *, plant=None, **options):
        """The controller (NTSMC or AVNTSMC) matching ``gains`` (a name in :attr:`gains`, a
        pytree, or the default) on this plant (or on ``plant``, another structure of it);
        ``options`` go to :func:`ntsmc`/:func:`avntsmc`."""
        return controller_for(self.resolve_gains(gains), self.plant if plant is None else plant,
                              **options)

    def closed_loop(self, gains=None, *, horizon=None, plant=None, controller_options=None,
                    **config) -> ClosedLoop:
        """A :class:`ClosedLoop` for ``gains`` (a name in :attr:`gains`, a pytree, or the default).

        ``plant`` replaces the scenario's plant structure (e.g. another Coriolis
        form); ``controller_options`` go to :func:`ntsmc`/:func:`avntsmc`;
        ``config`` to :class:`ClosedLoop`.
        """
        plant = self.plant if plant is None else plant
        ctrl = self.controller(gains, plant=plant, **(controller_options or {}))
        config.setdefault("sampling_period", self.sampling_period)
        config.setdefault("saturation", self.saturation)
        horizon = self.horizon if horizon is None and "num_steps" not in config else horizon
        return ClosedLoop(plant, ctrl, self.reference, horizon=horizon, **config)

    def loop_for(self, gains, cache: dict | None = None, **config) -> ClosedLoop:
        """:meth:`closed_loop` of ``gains``, one per program: ``cache`` (the caller's dict,
        one per loop configuration ``config``) keeps the loop built for each
        :func:`~vntsmc_jax.program_key`, so gains of the same law and schedule share it (new
        numbers never recompile) and other gains get their own."""
        gains = self.resolve_gains(gains)
        if cache is None:
            return self.closed_loop(gains, **config)
        key = program_key(gains)
        if key not in cache:
            cache[key] = self.closed_loop(gains, **config)
        return cache[key]

    def resolve_gains(self, gains=None):
        """Gains by name (``None``: the default controller) or passed through."""
        if gains is None:
            gains = self.default_controller
        if isinstance(gains, str):
            if gains not in self.gains:
                raise ValueError(f"scenario {self.name!r} has no controller {gains!r}; "
                                 f"choose from {sorted(self.gains)}")
            return self.gains[gains]
        return gains

    def arguments(self, gains=None):
        """``(gains, true_params, model_params, x0)`` for :meth:`ClosedLoop.__call__`."""
        return self.resolve_gains(gains), self.true_params, self.model_params, self.x0
