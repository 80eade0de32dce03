"""A tuning problem: scenario, parameterization, loops, realizations and the objective.

:class:`TuningProblem` owns two closed loops built from the same scenario by
:func:`~vntsmc_jax.study_loop`: a training loop (horizon ``train_horizon``, optional
gradient surrogates) and an evaluation loop (``validate_horizon``, exact).  Forward
simulations are identical; the surrogates touch gradients only.  Both run through the
engine's one scan driver and metrics (:func:`~vntsmc_jax.run_metrics`); the objective is
:func:`~tuning.objective.loss_terms` of those metrics.

Gradient (per step of the optimizer):

1. per realization b: ``(ℓ_b, g_b) = value_and_grad(ℓ)(θ)`` (``vmap``), through the
   checkpointed, optionally truncated scan of :func:`~vntsmc_jax.run_metrics`;
2. realizations whose ``ℓ_b`` or ``g_b`` is not finite are dropped (counted);
3. optionally each ``g_b`` is clipped to norm ``per_realization_clip``;
4. ``g = Σ ω_b g_b / Σ ω_b`` over the kept b, with ``ω`` the risk weights (mean or CVaR).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax import (
    Metrics,
    check_surrogate_width,
    program_key,
    run_metrics,
    study_loop,
    surrogate_saturation,
)
from vntsmc_jax.uncertainty import Realizations

from .defaults import tuning_defaults
from .objective import (
    ROUGHNESS_TERM,
    Weights,
    batch_objective,
    failure_surrogate,
    loss_terms,
    metrics_config,
    risk_weights,
    schedule_penalty,
)
from .parameterization import Parameterization, to_gains

__all__ = ["FORWARD_MAX_PARAMS", "GRADIENT_MODES", "GradientOptions", "StepValue", "TuningProblem",
           "take"]

Array = jax.Array


def take(batch: Realizations, idx) -> Realizations:
    """Rows ``idx`` of a batch of realizations (every leaf indexed on axis 0)."""
    return jax.tree.map(lambda v: v[idx], batch)


class GradientOptions(NamedTuple):
    """How gradients are made usable (module docs of :mod:`tuning.objective`).

    The defaults give the exact gradient of the simulated objective (checked against
    central differences by :func:`tuning.gradcheck.gradient_check`, which any surrogate
    can be checked with the same way).  The surrogates change the gradient, not the
    simulation: a straight-through saturation gradient, ``grad_eps > 0`` or
    ``surrogate_width > 0`` is no longer the derivative of the objective the methods are
    scored on, so they are options, off by default.

    ``surrogate_width = w > 0``: surrogate gradients of the non-smooth parts of the training
    loop (:mod:`vntsmc_jax._surrogate`).  The forward pass is exact (the training loop
    simulates the same trajectories, bit for bit); the backward pass differentiates smooth
    stand-ins of the boundary layer ``Ψ`` (``|y|`` smoothed as ``sqrt(y² + (wς)²)``: a layer
    ``(1 + w)`` times wider at ``y = 0``) and of the fractional powers ``|ε'|^a`` (``|ε'|``
    smoothed as ``sqrt(ε'² + w²)``).  ``saturation = "surrogate"`` adds the input
    saturation: a soft clip whose derivative is exact inside the limit and fades over
    ``w ū`` beyond it, so saturated samples pass a gradient the exact one does not have.
    It is a separate switch because that gradient is of another kind: where the torque
    saturates it is far from the exact one, not a small correction of it
    (``tests/test_surrogate_gradients.py`` measures both against central differences of
    the exact objective).  ``surrogate_width`` replaces ``grad_eps`` (giving both is an
    error).

    ``failure_width = w > 0``: a surrogate gradient of the objective's failure step
    (:func:`tuning.objective.failure_surrogate`): the term a run pays for losing tracking
    keeps its value and gets the derivative of a sigmoid in the log of its worst settled
    error, so that runs near or past ``lost_error`` pull the gains towards tracking.  The
    exact gradient of the step is 0 almost everywhere, while the step dominates the
    objective at the tuner's start (``benchmarks/gradient_quality.py`` measures the
    cosines with and without it).

    ``mode`` picks how the same derivative is computed (:data:`GRADIENT_MODES`): reverse
    mode (default), forward mode (``jax.jacfwd``: the tangents of every parameter carried
    through the same scan, equal to reverse mode to rounding), or ``"auto"``, by the
    parameter count (:data:`FORWARD_MAX_PARAMS`, measured).
    """

    truncate: int = 0  # samples per truncated-BPTT window (0: full gradient, the default)
    grad_eps: float = 0.0  # gradient-only smoothing of the fractional powers (0: exact)
    saturation: str = "exact"  # saturation gradient: "exact", "straight_through", "surrogate"
    per_realization_clip: float = 0.0  # clip each realization's gradient norm (0: off)
    surrogate_width: float = 0.0  # width of the surrogate gradients (0: off, exact)
    mode: str = "reverse"  # autodiff mode: "reverse", "forward" or "auto" (GRADIENT_MODES)
    failure_width: float = 0.0  # surrogate gradient of the failure step (0: off, exact)

    def resolved_mode(self, dim: int) -> str:
        """``"reverse"`` or ``"forward"`` for ``dim`` parameters (``"auto"``: forward up to
        :data:`FORWARD_MAX_PARAMS`)."""
        if self.mode == "auto":
            return "forward" if int(dim) <= FORWARD_MAX_PARAMS else "reverse"
        return self.mode

    def controller_options(self) -> dict | None:
        """The training controller's options (``None``: the defaults, exact)."""
        opts = {}
        if self.grad_eps:
            opts["grad_eps"] = self.grad_eps
        if self.surrogate_width:
            opts["surrogate_width"] = self.surrogate_width
        return opts or None

    def check(self) -> GradientOptions:
        """Raise on contradictory or out-of-range options; returns ``self``."""
        w = check_surrogate_width(self.surrogate_width)
        if self.saturation not in SATURATION_GRADIENTS:
            raise ValueError(f"saturation must be one of {SATURATION_GRADIENTS}, "
                             f"got {self.saturation!r}")
        if w and self.grad_eps:
            raise ValueError("surrogate_width smooths the powers' gradient already; "
                             "give grad_eps = 0 with it")
        if self.saturation == "surrogate" and not w:
            raise ValueError("saturation = 'surrogate' needs surrogate_width > 0")
        if self.mode not in GRADIENT_MODES:
            raise ValueError(f"gradient mode must be one of {GRADIENT_MODES}, got {self.mode!r}")
        fw = self.failure_width
        if not (isinstance(fw, int | float) and math.isfinite(fw) and fw >= 0):
            raise ValueError(f"failure_width must be a finite number >= 0, got {fw!r}")
        return self


SATURATION_GRADIENTS = ("exact", "straight_through", "surrogate")
#: ``GradientOptions.mode``: reverse mode (``jax.value_and_grad``: one backward pass
#: through the checkpointed scan whatever the parameter count), forward mode
#: (``jax.jacfwd``: one tangent per parameter carried through the same scan, no backward
#: pass and no rematerialization), or ``auto``: forward up to :data:`FORWARD_MAX_PARAMS`.
GRADIENT_MODES = ("reverse", "forward", "auto")
#: ``mode="auto"`` differentiates in forward mode up to this many parameters: the largest
#: count at which forward mode was measured cheaper per call (``python
#: benchmarks/gradient_modes.py``, the 2-core CPU machine shared with other jobs; seconds of
#: one one-candidate gradient call of the arm's 16-realization, 2 s training batch, reverse
#: / forward): the 10 constant gains 1.68 / 1.17 at the widened start (1.76 / 0.54 at the
#: paper gains), a 4-knot schedule (50 parameters) 2.33 / 4.11 and a 16-knot one (170)
#: 2.95 / 36.3 (at the paper gains).  The crossover lies between 10 and 50 parameters;
#: ``docs/measurements.md`` has the record.
FORWARD_MAX_PARAMS = 10


class StepValue(NamedTuple):
    """Output of :meth:`TuningProblem.value_and_grad`."""

    loss: Array  # () risk of ℓ over the training batch
    terms: dict  # {term: ()} risk-weighted terms
    grad: dict  # like θ
    kept: Array  # () number of realizations with a finite gradient


class TuningProblem:
    """Everything a tuner needs; methods are jit-compiled once per shape.

    Args:
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario`.
        par: the :class:`~tuning.parameterization.Parameterization`.
        train, validate: :class:`~vntsmc_jax.uncertainty.Realizations` (fixed), from
            :func:`~vntsmc_jax.sample_realizations` with different keys.
        weights: objective :class:`~tuning.objective.Weights`.
        train_horizon, validate_horizon: seconds (default: the scenario's
            :func:`~tuning.defaults.tuning_defaults`, the arm's 2 s and 4 s).
        gradient: :class:`GradientOptions`.
        chunk: realizations per forward evaluation call (bounded memory).
        devices: split each forward evaluation call's realizations over these local
            devices (``shard_map``: each device runs the same per-realization program on
            its share, and the objective is reduced from the gathered per-realization
            metrics as on one device).  ``None`` (default) or one device: one device runs
            it; a chunk that does not split evenly runs on one device.
        measurement_noise: give the loops the measurement stage
            (``uncertainty.has_measurement_noise``), as :func:`~vntsmc_jax.study_loop` does.
        export_cache: where the evaluator's compiled programs are kept as exported
            programs (:mod:`tuning.programs`): ``None`` (the default: on wherever JAX's
            persistent compilation cache is, unless ``VNTSMC_EXPORT_CACHE=off``), ``False``
            (off) or a directory.
    """

    def __init__(self, scenario, par: Parameterization, train: Realizations,
                 validate: Realizations, *, weights: Weights = Weights(),
                 train_horizon: float | None = None, validate_horizon: float | None = None,
                 gradient: GradientOptions = GradientOptions(), chunk: int = 64,
                 measurement_noise: bool = False, export_cache=None, devices=None):
        th, vh, _ = tuning_defaults(scenario)
        train_horizon = th if train_horizon is None else train_horizon
        validate_horizon = vh if validate_horizon is None else validate_horizon
        self.scenario, self.par, self.weights = scenario, par, weights.check()
        self.train, self.validate = train, validate
        self.gradient = gradient.check()
        surrogate_sat = gradient.saturation == "surrogate"
        g0 = par.template
        self.measurement_noise = bool(measurement_noise)
        self.export_cache = export_cache
        self.train_loop = study_loop(scenario, g0, horizon=train_horizon,
                                     measurement_noise=self.measurement_noise,
                                     controller_options=gradient.controller_options(),
                                     saturation_gradient=("exact" if surrogate_sat
                                                          else gradient.saturation))
        if surrogate_sat:
            surrogate_saturation(self.train_loop, gradient.surrogate_width)
        self.eval_loop = study_loop(scenario, g0, horizon=validate_horizon,
                                    measurement_noise=self.measurement_noise)
        self._eval_loops = {program_key(g0): self.eval_loop}
        self.validate_horizon = validate_horizon
        self.config = metrics_config(self.weights)
        if int(gradient.truncate) < 0:
            raise ValueError(f"truncate must be >= 0 samples, got {gradient.truncate}")
        self.chunk = int(chunk)
        self._vg = jax.jit(self._value_and_grad)
        self._fwd = jax.jit(self._forward, static_argnums=(2,))
        #: the local devices a forward evaluation call is split over (``()``: one)
        self.devices = tuple(devices) if devices is not None and len(devices) > 1 else ()
        self._fwd_split = None
        if self.devices:
            mesh = jax.sharding.Mesh(np.asarray(self.devices), ("realizations",))
            P = jax.sharding.PartitionSpec

            def split(gains, batch, which):
                return jax.shard_map(lambda g, b: self._forward(g, b, which), mesh=mesh,
                                     in_specs=(P(), P("realizations")),
                                     out_specs=P("realizations"), check_vma=False)(gains, batch)

            self._fwd_split = jax.jit(split, static_argnums=(2,))
        self._many = jax.jit(self._train_losses)

    # -- training ----------------------------------------------------------------------------
    def _run(self, loop, gains, real, truncate: int = 0) -> Metrics:
        return run_metrics(loop, gains, real.true_params, real.model_params, real.x0,
                           real.disturbance_params, real.measurement_params, self.config,
                           truncate=truncate)

    def _per_realization(self, raw, real):
        gains = to_gains(self.par, raw)
        m = self._run(self.train_loop, gains, real, self.gradient.truncate)
        terms = loss_terms(m, self.weights)
        if self.gradient.failure_width:
            terms["divergence"] = failure_surrogate(terms["divergence"], m, self.weights,
                                                    self.gradient.failure_width)
        pen = schedule_penalty(gains, self.weights)
        if pen is not None:  # the same for every realization: shifts the risk by its value
            terms[ROUGHNESS_TERM] = pen
        return sum(terms.values()), terms

    def _per_realization_grad(self, raw, real):
        """``((ℓ, terms), ∇ℓ)`` of one realization in the configured autodiff mode."""
        dim = sum(int(np.prod(np.shape(v))) for v in jax.tree_util.tree_leaves(raw))
        if self.gradient.resolved_mode(dim) == "reverse":
            return jax.value_and_grad(self._per_realization, has_aux=True)(raw, real)

        def f(r):  # the loss twice: differentiated, and carried out as the value
            loss, terms = self._per_realization(r, real)
            return loss, (loss, terms)

        grads, value = jax.jacfwd(f, has_aux=True)(raw)
        return value, grads

    def _value_and_grad(self, raw, train: Realizations) -> StepValue:
        return self._value_grad_parts(raw, train)[0]

    def _value_grad_parts(self, raw, train: Realizations):
        """``(StepValue, ℓ (B,), per-realization gradients)``: the batch step and its parts."""
        f = self._per_realization_grad
        (losses, terms), grads = jax.vmap(f, in_axes=(None, 0))(raw, train)
        leaves = jax.tree_util.tree_leaves(grads)
        finite = jnp.isfinite(losses)
        for g in leaves:
            finite = finite & jnp.all(jnp.isfinite(g.reshape(g.shape[0], -1)), axis=1)
        om = risk_weights(losses, self.weights)
        loss = jnp.sum(om * losses)
        tmean = {k: jnp.sum(om * v) for k, v in terms.items()}
        c = self.gradient.per_realization_clip
        if c:
            gn = jnp.sqrt(sum(jnp.sum(jnp.where(jnp.isfinite(g), g, 0.0).reshape(g.shape[0], -1)
                                      ** 2, axis=1) for g in leaves))
            scale = jnp.minimum(1.0, c / jnp.where(gn > 0, gn, 1.0))
        else:
            scale = jnp.ones_like(losses)
        omk = jnp.where(finite, om, 0.0)
        tot = jnp.sum(omk)
        omk = omk * scale / jnp.where(tot > 0, tot, 1.0)

        def combine(g):
            g = jnp.where(finite.reshape((-1,) + (1,) * (g.ndim - 1)), g, 0.0)
            return jnp.tensordot(omk, g, axes=1)

        grad = jax.tree_util.tree_map(combine, grads)
        grad = jax.tree_util.tree_map(lambda g: jnp.where(tot > 0, g, jnp.nan), grad)
        return StepValue(loss, tmean, grad, jnp.sum(finite)), losses, grads

    def batch_jacobian(self, raw, train: Realizations):
        """``(StepValue, ℓ (B,), ∂ℓ/∂θ)`` at ``θ = raw`` on any training batch (traceable):
        the batch step of :meth:`batch_value_and_grad`, each realization's loss and its
        gradient (θ's pytree with a leading axis of length B), from the same call."""
        return self._value_grad_parts(raw, train)

    def batch_value_and_grad(self, raw, train: Realizations) -> StepValue:
        """The pure (traceable) :meth:`value_and_grad` on any training batch ``train``: for
        evaluators that compile their own batching (:class:`~tuning.evaluator.ProblemEvaluator`)."""
        return self._value_and_grad(raw, train)

    def value_and_grad(self, raw) -> StepValue:
        """Training risk, its terms and the robust batch gradient at ``θ = raw``."""
        return self._vg(raw, self.train)

    def _train_losses(self, raws, train: Realizations):
        def one(raw):
            gains = to_gains(self.par, raw)
            return batch_objective(self._forward(gains, train, "train"), self.weights, gains)[0]

        return jax.vmap(one)(raws)

    def batch_losses(self, raws, train: Realizations):
        """The pure (traceable) :meth:`train_losses` on any training batch ``train``."""
        return self._train_losses(raws, train)

    def batch_realization_losses(self, raws, train: Realizations):
        """``(K, B)``: each realization's loss ℓ of ``K`` candidates (traceable, forward only;
        their risk is :meth:`batch_losses`)."""
        def one(raw):
            gains = to_gains(self.par, raw)
            loss = sum(loss_terms(self._forward(gains, train, "train"), self.weights).values())
            pen = schedule_penalty(gains, self.weights)  # the same for every realization
            return loss if pen is None else loss + pen

        return jax.vmap(one)(raws)

    def train_losses(self, raws: dict) -> np.ndarray:
        """Training risks ``(K,)`` of ``K`` candidate θ at once (forward only).

        ``raws`` holds each free gain stacked on a leading axis of length ``K``; all
        ``K × B`` rollouts run in one vectorized call (about twice the throughput of
        ``K`` separate calls here).  The forward counterpart of :meth:`value_and_grad`
        (:class:`~tuning.evaluator.ProblemEvaluator` batches the same function over flat
        vectors); compiles once per ``K``.
        """
        return np.asarray(self._many(raws, self.train))

    # -- evaluation --------------------------------------------------------------------------
    def _loop_for(self, gains, which: str):
        if which == "train":
            return self.train_loop
        return study_loop(self.scenario, gains, horizon=self.validate_horizon,
                          measurement_noise=self.measurement_noise, cache=self._eval_loops)

    def _forward(self, gains, batch: Realizations, which: str) -> Metrics:
        loop = self._loop_for(gains, which)
        return jax.vmap(lambda r: self._run(loop, gains, r))(batch)

    def metrics(self, gains, batch: Realizations | None = None, which: str = "validate") -> Metrics:
        """Metrics (B, ...) of ``gains`` on ``batch`` (default: the validation set), chunked.

        Gains of either kind are accepted (compiles once per kind and chunk shape).
        """
        batch = self.validate if batch is None else batch
        B = jax.tree_util.tree_leaves(batch)[0].shape[0]
        c = min(self.chunk, B)
        fwd = (self._fwd_split if self._fwd_split is not None and c % len(self.devices) == 0
               else self._fwd)  # a chunk that splits evenly over the devices, or one device
        out = []
        for i in range(0, B, c):
            idx = np.arange(i, i + c) % B  # pad the last chunk by wrapping: fixed shapes
            m = fwd(gains, take(batch, idx), which)
            keep = min(c, B - i)
            out.append(jax.tree_util.tree_map(lambda v, k=keep: np.asarray(v)[:k], m))
        return Metrics(*(np.concatenate(x) for x in zip(*out, strict=True)))

    def objective(self, gains, batch: Realizations | None = None, which: str = "validate"):
        """``(risk, {term: value}, metrics)`` of ``gains`` on a batch (forward only)."""
        m = self.metrics(gains, batch, which)
        loss, terms = batch_objective(Metrics(*(jnp.asarray(v) for v in m)), self.weights,
                                      gains)
        return float(loss), {k: float(v) for k, v in terms.items()}, m

    def raw_objective(self, raw, which: str = "validate"):
        """:meth:`objective` at ``θ = raw``."""
        batch = self.validate if which == "validate" else self.train
        return self.objective(to_gains(self.par, raw), batch, which)
