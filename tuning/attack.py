"""Worst-case plants: with the gains fixed, search the uncertainty box for the plant that breaks them.

The search space is an :class:`~vntsmc_jax.uncertainty.UncertaintyBox`: ``z ∈ [-1, 1]^d``
maps to one realization (:func:`~vntsmc_jax.uncertainty.realization`; the Monte Carlo
sets are this map at uniform ``z``).  The **badness** of one realization, run on the
target's horizon with its settle time, is

    b(z) = log( max_i max_{t_k >= settle_time} |e_i(t_k)| / lost_error )

(the metric ``max_error_settled``, :mod:`vntsmc_jax._metrics`), so ``b > 0`` exactly when
tracking is **lost** (:func:`vntsmc_jax.failures`); a **diverged** run has ``b =``
:data:`DIVERGED_BADNESS` (larger than any run that stays inside the divergence bound), and a
non-finite value is never returned (it counts as diverged).  A plant **fails** if ``b > 0``.

Methods (:data:`METHODS`), one driver (:func:`run_attack`), one budget in **evaluations**:
one forward rollout of one realization costs 1, one realization's value and gradient costs
``grad_cost`` (:data:`GRAD_COST`, the ratio measured by :func:`measure_grad_cost`; a fixed
number, so that a seed gives the same search whatever the machine's load):

* ``gradient``: a forward-only screening sample of uniform ``z``, then projected gradient
  ascent (``optax.adam``, projected onto the box by ``optax.projections.projection_box``)
  from its ``starts`` worst points at once (``vmap`` over starts: one batched backward
  pass per step), ``steps`` steps per round; the last update of a round (or the one when
  the next step no longer fits the budget) is scored by a forward batch, so no update goes
  unevaluated; rounds repeat (restarts from a fresh screening sample) until the budget is
  spent;
* ``random``: uniform ``z``;
* ``cmaes``: CMA-ES (the ``cmaes`` package, bounds ``[-1, 1]^d``) maximizing ``b``.

Each returns an :class:`AttackResult` with its search curve (best badness against
evaluations and wall time).  ``falsify=True`` stops a method at its first failing plant.
:func:`sensitivity` is the gradient of ``b`` at the box's centre ``z = 0`` (the nominal
parameters and initial state, mid-range disturbances), per coordinate of the box.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax import MetricsConfig, program_key, run_metrics, study_loop
from vntsmc_jax.uncertainty import UncertaintyBox, realization

from .defaults import tuning_defaults
from .progress import NoMeter

__all__ = ["DIVERGED_BADNESS", "GRAD_COST", "METHODS", "AttackOptions", "AttackResult",
           "Target", "attack_target", "badness", "evaluate", "measure_grad_cost",
           "run_attack", "sensitivity", "value_and_grad"]

Array = jax.Array

#: Badness of a diverged run (or of a non-finite one): above ``log(divergence_bound /
#: lost_error)`` for every built-in scenario (about 15 for the arm's bound of 1e6).
DIVERGED_BADNESS = 50.0
#: Evaluations charged for one realization's badness with its gradient (a forward rollout
#: is 1), at the methods' batch sizes: the gradient ascent's 16 starts in one value-and-grad
#: batch, against forward batches of 16 (``AttackOptions``: ``starts = chunk``, so the
#: backward batch is as full as the forward one).  Measured by :func:`measure_grad_cost`
#: with ``python benchmarks/attack_efficiency.py --presets --runs results/tune_s0
#: results/tune_s1 --scales 1.5 --costs-only`` (the folders of ``vntsmc tune --seed S
#: --out results/tune_sS``) on the 2-core CPU machine (load average 12-16): per plant 8.8
#: to 10.4 forward rollouts over the paper's four presets and the constant and scheduled
#: gains of two default tunes, median 9.84 (``docs/verify.md``).  Fixed here, so that a
#: seed's search does not depend on the machine's load; every ``vntsmc verify`` run and
#: the benchmark measure it again and record it, and report wall times beside evaluations.
GRAD_COST = 10.0
METHODS = ("gradient", "random", "cmaes")


class Target(NamedTuple):
    """What is attacked: the box, the loop of the gains' law, the settle time and threshold.

    Build with :func:`attack_target`; ``gains`` is an argument of :func:`evaluate` and
    :func:`value_and_grad` (new gains of the same kind reuse the compiled programs).
    """

    box: UncertaintyBox
    loop: Any
    config: MetricsConfig
    lost_error: float
    horizon: float
    fixed: tuple = ()  # ((index, z), ...): coordinates held at a value whatever the search
    program: Any = None  # vntsmc_jax.program_key of the gains: the law and its schedule
    #: ``forward(gains, realizations) -> Metrics`` of a batch on this loop and window, to
    #: run the forward rows with (e.g. a tuning problem's compiled validation program,
    #: :meth:`tuning.problem.TuningProblem.metrics`); ``None``: the target's own program
    forward: Any = None

    def apply_fixed(self, z) -> np.ndarray:
        """``z`` (d,) or (B, d) with the fixed coordinates set (numpy)."""
        z = np.array(z, dtype=float)
        for i, v in self.fixed:
            z[..., i] = v
        return z


def attack_target(scenario, gains, box: UncertaintyBox, *, horizon: float | None = None,
                  settle_time: float | None = None, fixed: dict | None = None,
                  forward=None) -> Target:
    """The :class:`Target` of ``gains``' law on ``scenario`` over ``box``.

    Defaults: the scenario's validation horizon and settle time
    (:func:`~tuning.defaults.tuning_defaults`: the arm 4 s and 0.5 s, the spacecraft 15 s
    and 3 s), the horizon and window on which a tuning run scores its stress set.
    ``fixed``: ``{coordinate name: z}`` held whatever the search (e.g. ``{"payload": 1.0}``).
    ``forward``: :attr:`Target.forward` (the gradient methods still compile their own
    value-and-gradient program).

    Raises:
        ValueError: a scenario without ``lost_error``, a box of another scenario, a
            horizon or settle time out of range, an unknown coordinate name or a fixed
            value outside ``[-1, 1]``.
    """
    if scenario.lost_error is None:
        raise ValueError(f"scenario {scenario.name!r} has no lost_error: nothing can fail")
    if box.scenario_name != scenario.name:
        raise ValueError(f"the box is of scenario {box.scenario_name!r}, not {scenario.name!r}")
    d = tuning_defaults(scenario)
    horizon = d.validate_horizon if horizon is None else float(horizon)
    settle = d.settle_time if settle_time is None else float(settle_time)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a finite number > 0, got {horizon!r}")
    if not (math.isfinite(settle) and 0 <= settle < horizon):
        raise ValueError(f"settle time must lie in [0, horizon = {horizon:g}), got {settle!r}")
    held = []
    for name, v in (fixed or {}).items():
        i = box.index(name)
        v = float(v)
        if not (math.isfinite(v) and -1.0 <= v <= 1.0):
            raise ValueError(f"fixed coordinate {name!r}: z must lie in [-1, 1], got {v!r}")
        held.append((i, v))
    noise = box.measurement_seed is not None and box.uncertainty.has_measurement_noise
    loop = study_loop(scenario, gains, horizon=horizon, measurement_noise=noise)
    loop.check_inputs(gains, scenario.x0)
    return Target(box, loop, MetricsConfig(settle_time=settle), float(scenario.lost_error),
                  horizon, tuple(sorted(held)), program_key(gains), forward)


def badness(metrics, lost_error: float):
    """``(b, diverged)`` of (a batch of) metrics (module docs); never NaN."""
    worst = jnp.max(jnp.asarray(metrics.max_error_settled), axis=-1)
    bad = jnp.asarray(metrics.diverged).astype(bool) | ~jnp.isfinite(worst)
    tiny = 1e-12 * lost_error
    safe = jnp.where(bad, lost_error, jnp.maximum(worst, tiny))
    b = jnp.log(safe / lost_error)
    return jnp.where(bad, jnp.asarray(DIVERGED_BADNESS, b.dtype), b), bad


def _realization(target: Target, scale, z):
    """The realization at ``z`` (d,), the fixed coordinates held (traceable)."""
    if target.fixed:
        idx = np.asarray([i for i, _ in target.fixed])
        z = z.at[idx].set(jnp.asarray([v for _, v in target.fixed], z.dtype))
    return realization(target.box, z, scale=scale)


def _one(target: Target, gains, scale, z, checkpoint: bool = True, block: int | None = None):
    r = _realization(target, scale, z)
    m = run_metrics(target.loop, gains, r.true_params, r.model_params, r.x0,
                    r.disturbance_params, r.measurement_params, target.config, block=block,
                    checkpoint=checkpoint)
    return badness(m, target.lost_error)


# The compiled programs, one per (law, box family, horizon, window, threshold, fixed
# coordinates): the box's scale is an argument of the program, so the boxes of every scale of
# one uncertainty model share it, and a new target of the same description (another job,
# other gains of the same kind) reuses it.
_COMPILED: dict = {}
_RAN: set = set()  # (program, batch size) pairs that have run: compiled, no warm-up needed


def _compiled(target: Target, which: str):
    loop = target.loop
    key = (target.program, target.box.family, loop.num_steps, loop.measurement is not None,
           target.config, target.lost_error, target.fixed, which)
    fn = _COMPILED.get(key)
    if fn is None:
        if which == "forward":
            fn = jax.jit(jax.vmap(lambda g, s, z: _one(target, g, s, z), in_axes=(None, None, 0)))
        else:
            def vg(g, s, z):
                (b, bad), grad = jax.value_and_grad(lambda zz: _one(target, g, s, zz),
                                                    has_aux=True)(z)
                ok = jnp.all(jnp.isfinite(grad)) & ~bad
                return b, bad, jnp.where(ok, grad, jnp.zeros_like(grad))

            fn = jax.jit(jax.vmap(vg, in_axes=(None, None, 0)))
        _COMPILED[key] = fn
    return fn


_MAPS: dict = {}  # the batched map z -> realizations of Target.forward, one per box family


def _realizations(target: Target):
    key = (target.box.family, target.fixed)
    fn = _MAPS.get(key)
    if fn is None:
        fn = jax.jit(jax.vmap(lambda s, z: _realization(target, s, z), in_axes=(None, 0)))
        _MAPS[key] = fn
    return fn


def _scale(target: Target):
    return jnp.asarray(target.box.scale, jnp.asarray(target.box.scenario.x0.x1).dtype)


def evaluate(target: Target, gains, z) -> tuple[np.ndarray, np.ndarray]:
    """Badness ``(B,)`` and diverged flags ``(B,)`` of a batch ``z`` (B, d), forward only."""
    z = target.box.check(z, batch=True)
    if target.forward is not None:  # the realizations mapped here, run by that program
        real = _realizations(target)(_scale(target), jnp.asarray(z))
        b, bad = badness(target.forward(gains, real), target.lost_error)
        return np.asarray(b), np.asarray(bad)
    fn = _compiled(target, "forward")
    b, bad = fn(gains, _scale(target), jnp.asarray(z))
    _RAN.add((fn, len(z)))
    return np.asarray(b), np.asarray(bad)


def value_and_grad(target: Target, gains, z):
    """``(b, diverged, ∂b/∂z)`` of a batch ``z`` (B, d): one batched backward pass.

    A diverged realization, or one whose gradient is not finite, gets a zero gradient
    (flagged by ``diverged``; its badness is :data:`DIVERGED_BADNESS`).
    """
    z = target.box.check(z, batch=True)
    fn = _compiled(target, "grad")
    b, bad, g = fn(gains, _scale(target), jnp.asarray(z))
    _RAN.add((fn, len(z)))
    return np.asarray(b), np.asarray(bad), np.asarray(g)


def sensitivity(target: Target, gains, batch: int = 1) -> dict:
    """``∂b/∂z_j`` at the box's centre ``z = 0``, per coordinate name (the box's units: a
    unit step is half the coordinate's range).  ``batch``: pad to this batch size to reuse
    a compiled gradient program of that size."""
    z = np.zeros((max(int(batch), 1), target.box.dim))
    b, _, g = value_and_grad(target, gains, z)
    return {"badness": float(b[0]),
            "gradient": dict(zip(target.box.names, map(float, g[0]), strict=True))}


def measure_grad_cost(target: Target, gains, batch: int, repeats: int = 2,
                      forward_batch: int | None = None, warm: bool = False) -> dict:
    """Seconds of a value-and-grad batch of ``batch`` realizations and of forward batches of
    ``batch`` and of ``forward_batch`` (default ``batch``) realizations, all compiled first,
    in the same process.  ``ratio``: grad / forward at the same batch size;
    ``per_realization_ratio``: seconds per realization of the gradient batch over those of
    the ``forward_batch`` batch (what the methods' batch sizes cost).  ``warm``: the
    programs have run at these sizes already (no warm-up call); with ``forward_batch ==
    batch`` one forward batch serves both ratios."""
    rng = np.random.default_rng(0)
    fb = int(batch) if forward_batch is None else int(forward_batch)
    z = rng.uniform(-1, 1, (int(batch), target.box.dim))
    zf = rng.uniform(-1, 1, (fb, target.box.dim))
    fwd = _compiled(target, "forward")
    vg = _compiled(target, "grad")
    s = _scale(target)
    calls = [("f", fwd, z), ("g", vg, z)] + ([("ff", fwd, zf)] if fb != int(batch) else [])
    if not warm:
        for _, f, a in calls:
            jax.block_until_ready(f(gains, s, a))
    times = {k: [] for k, _, _ in calls}
    for _ in range(int(repeats)):
        for k, f, a in calls:
            t0 = time.perf_counter()
            jax.block_until_ready(f(gains, s, a))
            times[k].append(time.perf_counter() - t0)
    times.setdefault("ff", times["f"])
    f, ff, g = (min(times[k]) for k in ("f", "ff", "g"))
    return {"batch": int(batch), "forward_batch": fb, "forward_s": f,
            "forward_batch_s": ff, "grad_s": g, "ratio": g / f,
            "per_realization_ratio": (g / int(batch)) / (ff / fb)}


# -- the driver ------------------------------------------------------------------------------
class AttackOptions(NamedTuple):
    """Settings of the methods (defaults documented; all sizes fixed: one compile each)."""

    chunk: int = 16  # forward batch (random, screening) and CMA-ES population
    starts: int = 16  # gradient: simultaneous ascents (the batch of its backward pass)
    steps: int = 6  # gradient: Adam steps per round
    screen: int = 64  # gradient: screening sample per round (multiple of chunk)
    learning_rate: float = 0.1  # gradient: Adam step (z units)
    sigma: float = 0.5  # cmaes: initial step size (z units)
    grad_cost: float = GRAD_COST  # evaluations per realization with its gradient

    def check(self) -> AttackOptions:
        for k in ("chunk", "starts", "steps", "screen"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{k} must be an int >= 1, got {v!r}")
        if self.screen < self.starts:
            raise ValueError(f"screen ({self.screen}) must be >= starts ({self.starts})")
        for k in ("learning_rate", "sigma", "grad_cost"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be a finite number > 0, got {v!r}")
        return self


class AttackResult(NamedTuple):
    """One method's search (curves: one entry per evaluated batch)."""

    method: str
    seed: int
    z: np.ndarray  # (d,) the worst plant found
    badness: float  # its badness
    diverged: bool
    failed: bool  # badness > 0 (lost or diverged)
    evals: float  # evaluations spent
    budget: float
    first_failure: float | None  # evaluations when the first failing plant was found
    first_failure_seconds: float | None
    curve_evals: tuple  # evaluations after each batch
    curve_best: tuple  # best badness so far after each batch
    curve_seconds: tuple  # wall seconds after each batch (compilation excluded)
    seconds: float  # wall time of the search
    forward_rollouts: int
    gradient_rollouts: int

    @property
    def lost(self) -> bool:
        return self.failed and not self.diverged

    def to_dict(self, box: UncertaintyBox | None = None) -> dict:
        d = {k: v for k, v in self._asdict().items() if k != "z"}
        d["z"] = [float(v) for v in self.z]
        d["lost"] = self.lost
        for k in ("curve_evals", "curve_best", "curve_seconds"):
            d[k] = [float(v) for v in d[k]]
        if box is not None:
            d["names"] = list(box.names)
        return d


class _Stop(Exception):
    pass


class _Book:
    """Counts evaluations, keeps the best point and the curve; stops the search."""

    def __init__(self, budget, falsify, bar, fix=None):
        self.budget, self.falsify, self.bar, self.fix = float(budget), bool(falsify), bar, fix
        self.used = 0.0
        self.best_b, self.best_z, self.best_bad = -math.inf, None, False
        self.first = None
        self.first_s = None
        self.ce, self.cb, self.cs = [], [], []
        self.t0 = time.perf_counter()
        self.nf = self.ng = 0

    def left(self) -> float:
        return self.budget - self.used

    def record(self, z, b, bad, cost_each: float, grad: bool):
        b = np.asarray(b, float)
        k = len(b)
        self.used += cost_each * k
        if grad:
            self.ng += k
        else:
            self.nf += k
        i = int(np.argmax(b))
        if b[i] > self.best_b:
            self.best_b, self.best_z, self.best_bad = float(b[i]), np.array(z[i]), bool(bad[i])
            if self.fix is not None:
                self.best_z = self.fix(self.best_z)
        now = time.perf_counter() - self.t0
        if self.first is None and np.any(b > 0):
            # the evaluation count at the first failing row of this batch
            j = int(np.argmax(b > 0))
            self.first = self.used - cost_each * (k - 1 - j)
            self.first_s = now
        self.ce.append(self.used)
        self.cb.append(self.best_b)
        self.cs.append(now)
        self.bar.update(cost_each * k)
        self.bar.set_postfix_str(f"worst {self.best_b:.3g}")
        if self.falsify and self.first is not None:
            raise _Stop
        if self.left() < 1.0 - 1e-9:
            raise _Stop


def _forward_rows(target, gains, book: _Book, z, chunk: int):
    """Evaluate rows ``z`` in fixed chunks within the budget; returns their badness."""
    out = []
    for i in range(0, len(z), chunk):
        rows = z[i:i + chunk]
        m = min(len(rows), int(math.floor(book.left() + 1e-9)))
        if m < 1:
            raise _Stop
        rows = rows[:m]
        padded = np.concatenate([rows, np.zeros((chunk - m, z.shape[1]))]) if m < chunk else rows
        b, bad = evaluate(target, gains, padded)
        out.append(b[:m])
        book.record(rows, b[:m], bad[:m], 1.0, False)
    return np.concatenate(out)


def _random(target, gains, book, rng, opt: AttackOptions):
    while True:
        _forward_rows(target, gains, book, rng.uniform(-1.0, 1.0, (opt.chunk, target.box.dim)),
                      opt.chunk)


def _cmaes(target, gains, book, rng, opt: AttackOptions, seed: int):
    from cmaes import CMA

    d = target.box.dim
    bounds = np.tile([-1.0, 1.0], (d, 1))
    es = CMA(mean=np.zeros(d), sigma=opt.sigma, bounds=bounds, seed=seed,
             population_size=opt.chunk)
    while True:
        zs = np.clip(np.stack([es.ask() for _ in range(es.population_size)]), -1.0, 1.0)
        b = _forward_rows(target, gains, book, zs, opt.chunk)
        es.tell([(zs[i], -float(b[i])) for i in range(len(b))])
        if es.should_stop():
            es = CMA(mean=rng.uniform(-1.0, 1.0, d), sigma=opt.sigma, bounds=bounds,
                     seed=int(rng.integers(2**31)), population_size=opt.chunk)


def _gradient(target, gains, book, rng, opt: AttackOptions):
    import optax
    from optax.projections import projection_box

    d = target.box.dim
    tx = optax.adam(opt.learning_rate)
    step_cost = opt.grad_cost * opt.starts
    while True:
        screen = rng.uniform(-1.0, 1.0, (opt.screen, d))
        b = _forward_rows(target, gains, book, screen, opt.chunk)
        order = np.argsort(-b, kind="stable")[:opt.starts]
        z = jnp.asarray(screen[order])
        state = tx.init(z)
        for k in range(opt.steps):
            if book.left() < step_cost:
                if k:  # the last update, not evaluated yet: a forward batch, then uniform draws
                    _forward_rows(target, gains, book, np.asarray(z), opt.chunk)
                _random(target, gains, book, rng, opt)  # spends the rest, then stops
            bz, bad, g = value_and_grad(target, gains, np.asarray(z))
            book.record(np.asarray(z), bz, bad, opt.grad_cost, True)
            # ascent on b: optax minimizes, so its update follows -∂b/∂z
            updates, state = tx.update(-jnp.asarray(g), state, z)
            z = projection_box(optax.apply_updates(z, updates), -1.0, 1.0)
        _forward_rows(target, gains, book, np.asarray(z), opt.chunk)  # the round's last update


def run_attack(target: Target, gains, method: str, *, budget_evals: float, seed: int = 0,
               falsify: bool = False, options: AttackOptions = AttackOptions(),
               meter=None) -> AttackResult:
    """Search ``target``'s box for the worst plant of ``gains`` with ``method``.

    Args:
        target: from :func:`attack_target`.
        gains: the fixed gains (constant or scheduled, of the target loop's kind).
        method: one of :data:`METHODS`.
        budget_evals: evaluations (forward rollouts of one realization; a gradient costs
            ``options.grad_cost``), a finite number >= 1.
        seed: the search's seed (same seed, same search).
        falsify: stop at the first plant with ``b > 0``.
        options: :class:`AttackOptions`.
        meter: a progress meter (:mod:`tuning.progress`; default none).

    Compilation happens before the clock starts (one forward and, for ``gradient``, one
    gradient program); ``seconds`` is the search's wall time.
    """
    if method not in METHODS:
        raise ValueError(f"unknown attack method {method!r}; choose from {', '.join(METHODS)}")
    budget = float(budget_evals)
    if not (math.isfinite(budget) and budget >= 1):
        raise ValueError(f"budget must be a finite number of evaluations >= 1, got "
                         f"{budget_evals!r}")
    opt = options.check()
    d = target.box.dim
    # compile outside the clock (a program that has run at this size already is compiled)
    if (_compiled(target, "forward"), opt.chunk) not in _RAN:
        evaluate(target, gains, np.zeros((opt.chunk, d)))
    if method == "gradient" and (_compiled(target, "grad"), opt.starts) not in _RAN:
        value_and_grad(target, gains, np.zeros((opt.starts, d)))
    bar = (meter or NoMeter()).start(budget, method, "evals")
    book = _Book(budget, falsify, bar, target.apply_fixed)
    rng = np.random.default_rng(int(seed))
    try:
        if method == "random":
            _random(target, gains, book, rng, opt)
        elif method == "cmaes":
            _cmaes(target, gains, book, rng, opt, int(seed))
        else:
            _gradient(target, gains, book, rng, opt)
    except _Stop:
        pass
    finally:
        bar.close()
    best_z = np.zeros(d) if book.best_z is None else book.best_z
    return AttackResult(
        method=method, seed=int(seed), z=best_z, badness=float(book.best_b),
        diverged=book.best_bad, failed=bool(book.best_b > 0), evals=float(book.used),
        budget=budget, first_failure=book.first, first_failure_seconds=book.first_s,
        curve_evals=tuple(book.ce), curve_best=tuple(book.cb), curve_seconds=tuple(book.cs),
        seconds=time.perf_counter() - book.t0, forward_rollouts=book.nf,
        gradient_rollouts=book.ng)
