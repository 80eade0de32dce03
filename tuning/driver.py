"""One driver for every tuning method: budget, compilation, validation, checkpoints.

:func:`run_method` runs a :class:`~tuning.methods.Method` against an
:class:`~tuning.methods.Evaluator` and owns, the same way for every method:

* **budget**: a count of evaluations (``budget_evals``, deterministic: the same command and
  seed give the same result on any machine and under any load) and/or ``budget_seconds`` of
  search time. ``budget_evals`` counts rollouts of the training batch: a forward candidate
  costs 1, a candidate with its gradient costs ``grad_cost`` (default :data:`GRAD_COST`,
  about what ``vntsmc bench`` measures as ``grad_over_forward``). A query is not started
  when less than half of it fits in what is left of either budget. Seconds: the evaluator's
  ``losses`` / ``value_and_grad`` calls (``eval_seconds``) plus the method's own
  ``ask``/``tell`` (``method_seconds``, e.g. CMA-ES's linear algebra). Compilation does not
  count: before the first query of each new ``(K, grad)`` shape the driver calls
  ``evaluator.compile(K, grad)`` and adds what it returns to ``compile_seconds``, and the
  time JAX spends compiling during a validation (its first call of the validation program:
  ``jax.monitoring`` events, :func:`compile_seconds_here`) counts there too. Validation
  does not count either (``validation_seconds``, the rest of its seconds): it costs the
  same per validation whichever method runs, and ``validate_every`` bounds how often it
  happens, so counting it would only penalize methods whose incumbent improves often. A
  query is not started when less than half of it (the last query of the same ``(K, grad)``
  shape, evaluation and ``tell``) fits in what is left, so a method overruns the budget by
  at most about half a query, whatever a query costs (a smoothed-gradient step costs ~20
  forward candidates); a started query completes.
* **best-by-validation**: the method's incumbent is validated when it has changed and at
  least ``validate_every`` queries have passed since the last validation (queries, not
  seconds, so that a run is reproducible and can be resumed exactly), and once at the end;
  the best validated θ is the result.  After ``patience`` validations in a row without
  improvement the run stops early, or, with ``restarts=True``, the method restarts
  (``method.init`` from the best validated θ with the seed ``seed + 7919 r`` for the
  ``r``-th restart; the same when the method says it is ``done``), so a search uses its
  whole budget.  A restart is logged in the checkpoint and replayed on resume.
  (:class:`Validation`: when and how; :class:`Budget`: what is left; :class:`Checkpoint`:
  what is kept.)
* **stopping**: budget, ``max_queries``, the method's ``done``, patience, or Ctrl-C
  (``KeyboardInterrupt`` from the evaluator or the callback: the checkpoint is written and
  the best so far returned with ``interrupted=True``).
* **per-realization queries** (``Query.per``, the prox-linear method's): the evaluator's
  ``realizations`` answers each training realization's loss (with ``grad``, its
  gradient: the Jacobian), at the same cost in units as the plain query of that shape
  (the Jacobian is the batch gradient's program without the sum over realizations); the
  log keeps them for the replay.  An evaluator without ``realizations`` answers as one
  realization.
* **non-finite results**: non-finite losses become ``+inf`` (:func:`make_result`); a query
  with no usable row (no finite loss, or no finite gradient row when it asked for
  gradients) is counted in ``skipped``; nothing raises.
* **checkpoints** (JSON, never pickle; strict: non-finite numbers are ``null``), written
  atomically to ``out/checkpoint_<label>.json`` every ``checkpoint_every`` queries and at
  the end: the method's name, seed, θ0, the log of every query (points, losses,
  gradients) and the driver's bookkeeping.  ``resume=True`` re-initializes the method with
  the same seed, replays the log through ``ask``/``tell`` without evaluating (each asked
  batch must equal the logged one to 1e-12, else :class:`ReplayError`) and continues, so a
  resumed run ends exactly where an uninterrupted one would.  The final validation is
  not part of the checkpoint (it would change a continued run's decisions).
* **progress**: a meter object (:mod:`tuning.progress`; default a ``tqdm.auto`` bar on a
  terminal or in a notebook, plain lines at a modest rate in a log file) over the budget.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vntsmc_jax.io import atomic_write_text, dumps, to_json

from .defaults import GRAD_COST
from .methods.base import Evaluator, Method, Query, Result, finite_rows, make_result
from .progress import default_meter

__all__ = ["COMPILE_EVENTS", "GRAD_COST", "RESTART_SEED_STEP", "Budget", "Checkpoint", "Clock",
           "ReplayError", "RunResult", "Validation", "checkpoint_path", "compile_seconds_here",
           "query_cost", "run_method"]

FORMAT = 1

#: ``jax.monitoring`` duration events of compilation: tracing, lowering, XLA compile.
COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/backend_compile_duration")
_COMPILING = threading.local()
_LISTEN_LOCK = threading.Lock()
_LISTENING = False


def _listen(event: str, duration: float, **_) -> None:
    if event in COMPILE_EVENTS:
        _COMPILING.seconds = getattr(_COMPILING, "seconds", 0.0) + float(duration)


def compile_seconds_here() -> float:
    """Seconds JAX has spent compiling (:data:`COMPILE_EVENTS`) in the calling thread since
    the first call of this function in the process (which starts listening): the difference
    of two calls is the compile time of the work between them."""
    global _LISTENING
    if not _LISTENING:
        with _LISTEN_LOCK:
            if not _LISTENING:
                import jax

                jax.monitoring.register_event_duration_secs_listener(_listen)
                _LISTENING = True
    return getattr(_COMPILING, "seconds", 0.0)
#: The r-th restart re-initializes the method with ``seed + RESTART_SEED_STEP * r``.
RESTART_SEED_STEP = 7919
HISTORY = ("event", "seconds", "wall", "queries", "evaluations", "train", "validation",
           "best_validation")


class ReplayError(RuntimeError):
    """A checkpoint's log does not replay: different method settings, seed or code."""


class RunResult(NamedTuple):
    """Outcome of :func:`run_method` (seconds are cumulative over resumed runs)."""

    theta: np.ndarray  # (d,) best θ by validation (θ0 if nothing was validated)
    validation: float  # its validation objective (NaN if nothing was validated)
    train: float  # its training objective
    evaluations: int  # candidates scored
    queries: int  # batched evaluator calls
    gradient_evaluations: int  # candidates scored with a gradient
    compile_seconds: float
    eval_seconds: float  # in the evaluator's losses / value_and_grad
    method_seconds: float  # in the method's ask / tell (with eval_seconds: the budget clock)
    validation_seconds: float
    wall_seconds: float
    history: dict  # lists (HISTORY keys), one entry per incumbent improvement or validation
    stop: str  # budget, max_queries, done, patience or interrupted
    interrupted: bool
    skipped: int  # queries with no usable result
    method: str
    uses_gradient: bool
    units: float = 0.0  # evaluation units used (forward candidates + grad_cost × gradient ones)
    restarts: int = 0  # restarts on patience or done


def query_cost(k: int, grad: bool, grad_cost: float = GRAD_COST) -> float:
    """Evaluation units of a query of ``k`` candidates (``grad_cost`` each with gradients).

    >>> query_cost(8, False), query_cost(2, True)
    (8.0, 10.0)
    """
    return float(k) * (float(grad_cost) if grad else 1.0)


def checkpoint_path(out: str | Path, label: str) -> Path:
    """``out/checkpoint_<label>.json`` (characters outside ``[A-Za-z0-9._-]`` become ``_``)."""
    return Path(out) / f"checkpoint_{re.sub(r'[^A-Za-z0-9._-]', '_', label)}.json"


def _array(x, fill: float = math.nan) -> np.ndarray:
    a = np.array(x, dtype=float)  # None -> nan
    a[np.isnan(a)] = fill
    return a


def _num(x) -> float:
    return math.nan if x is None else float(x)


class _Book:
    """The driver's bookkeeping (everything a checkpoint needs besides the log)."""

    def __init__(self, theta0: np.ndarray):
        self.queries = self.evaluations = self.gradient_evaluations = self.skipped = 0
        self.restarts = 0
        self.units = 0.0
        self.eval_seconds = self.method_seconds = self.compile_seconds = 0.0
        self.validation_seconds = 0.0
        self.wall_seconds = 0.0
        self.best_theta, self.best_val, self.best_train = theta0.copy(), math.nan, math.inf
        self.validated: np.ndarray | None = None  # the incumbent last validated
        self.last_val_query = -1
        self.stale = 0
        self.last_train = math.inf
        self.history: dict = {k: [] for k in HISTORY}

    def to_json(self) -> dict:
        return to_json(dict(vars(self)))

    @classmethod
    def from_json(cls, d: dict, theta0: np.ndarray) -> _Book:
        b = cls(theta0)
        for k in ("queries", "evaluations", "gradient_evaluations", "skipped", "last_val_query",
                  "stale"):
            setattr(b, k, int(d[k]))
        b.restarts, b.units = int(d.get("restarts", 0)), float(d.get("units", 0.0))
        for k in ("eval_seconds", "method_seconds", "compile_seconds", "validation_seconds",
                  "wall_seconds"):
            setattr(b, k, float(d[k]))
        b.best_theta = _array(d["best_theta"])
        b.best_val = _num(d["best_val"])
        b.best_train, b.last_train = (math.inf if d[k] is None else float(d[k])
                                      for k in ("best_train", "last_train"))
        b.validated = None if d["validated"] is None else _array(d["validated"])
        b.history = {k: (list(v) if k == "event" else [_num(x) for x in v])
                     for k, v in d["history"].items()}
        return b

    @property
    def budget_used(self) -> float:
        return self.eval_seconds + self.method_seconds

    def count(self, query: Query, result: Result, units: float) -> None:
        """Book a scored query: queries, units, candidates, and whether it was usable."""
        k, grad = query.points.shape[0], bool(query.grad)
        usable = np.isfinite(result.losses) & (finite_rows(result.grads) if grad else True)
        self.queries += 1
        self.units += units
        self.evaluations += k
        self.gradient_evaluations += k if grad else 0
        self.skipped += 0 if usable.any() else 1

    def event(self, kind: str, train: float, validation: float = math.nan):
        best = self.best_val
        for k, v in zip(HISTORY, (kind, self.budget_used, self.wall_seconds, self.queries,
                                  self.evaluations, train, validation, best), strict=True):
            self.history[k].append(v)


def _per_realization(evaluator: Evaluator, points: np.ndarray, grad: bool) -> Result:
    """A ``per`` query's answer: the evaluator's ``realizations``, or, for an evaluator
    without it, its objective as one realization (``B = 1``)."""
    if hasattr(evaluator, "realizations"):
        return make_result(*evaluator.realizations(points, grad))
    if grad:
        f, g = evaluator.value_and_grad(points)
        f, g = np.asarray(f, dtype=float), np.asarray(g, dtype=float)
        return make_result(f, g, f[:, None], g[:, None, :])
    f = np.asarray(evaluator.losses(points), dtype=float)
    return make_result(f, None, f[:, None])


def _evaluate(evaluator: Evaluator, query: Query, book: _Book) -> Result:
    """Score a query (its seconds to ``book.eval_seconds``) and check the answer's shapes."""
    points, grad, k = query.points, query.grad, query.points.shape[0]
    t = time.perf_counter()
    if query.per:
        result = _per_realization(evaluator, points, grad)
    else:
        result = (make_result(*evaluator.value_and_grad(points)) if grad
                  else make_result(evaluator.losses(points)))
    book.eval_seconds += time.perf_counter() - t
    if result.losses.shape != (k,) or (grad and result.grads.shape != points.shape):
        raise RuntimeError(f"the evaluator answered {k} points with shapes "
                           f"{result.losses.shape}, "
                           f"{None if result.grads is None else result.grads.shape}")
    return result


def _entry(query: Query, result: Result) -> dict:
    e = {"points": to_json(query.points), "grad": bool(query.grad),
         "losses": to_json(result.losses),
         "grads": None if result.grads is None else to_json(result.grads)}
    if query.per:
        e.update(per=True, per_losses=to_json(result.per_losses),
                 jacobian=None if result.jacobian is None else to_json(result.jacobian))
    return e


def _replay(method: Method, state, log: list, seed: int):
    for i, e in enumerate(log):
        if "restart" in e:
            state = method.init(_array(e["theta"]), seed + RESTART_SEED_STEP * int(e["restart"]))
            continue
        state, q = method.ask(state)
        pts = np.asarray(q.points, dtype=float)
        ref = _array(e["points"])
        if (bool(q.grad) != e["grad"] or bool(q.per) != e.get("per", False)
                or pts.shape != ref.shape
                or not np.allclose(pts, ref, rtol=0.0, atol=1e-12)):
            raise ReplayError(
                f"checkpoint replay diverged at query {i + 1} of {len(log)}: the method asked "
                f"for {pts.shape[0]} points (grad={bool(q.grad)}), the log has {ref.shape[0]} "
                f"(grad={e['grad']}) at other points; the checkpoint was written with other "
                "method settings, seed or code: rerun without resume or delete it")
        grads = None if e["grads"] is None else _array(e["grads"])
        per = None if e.get("per_losses") is None else _array(e["per_losses"], math.inf)
        jac = None if e.get("jacobian") is None else _array(e["jacobian"])
        state = method.tell(state, q, make_result(_array(e["losses"], math.inf), grads, per,
                                                  jac))
    return state


class Budget:
    """What a run may spend, and how it is measured (module docs, **budget**).

    Search ``seconds`` (evaluator + method, ``math.inf``: none), evaluation units ``evals``
    (``None``: none; a forward candidate costs 1, one with its gradient ``grad_cost``) and
    ``max_queries`` (``None``: none).
    """

    def __init__(self, seconds: float = math.inf, evals: float | None = None,
                 grad_cost: float = GRAD_COST, max_queries: int | None = None):
        if evals is not None and not (math.isfinite(evals) and evals > 0):
            raise ValueError(f"budget_evals must be a finite number > 0, got {evals}")
        if not grad_cost > 0:
            raise ValueError(f"grad_cost must be > 0, got {grad_cost}")
        if max_queries is None and evals is None and not math.isfinite(seconds):
            raise ValueError("give a finite budget_seconds, budget_evals or max_queries")
        self.seconds, self.evals, self.grad_cost = seconds, evals, grad_cost
        self.max_queries = max_queries
        self.by_seconds = math.isfinite(seconds)
        self.by_evals = evals is not None

    def stop(self, book: _Book) -> str:
        """``"max_queries"`` or ``"budget"`` when spent, else ``""``."""
        if self.max_queries is not None and book.queries >= self.max_queries:
            return "max_queries"
        if book.budget_used >= self.seconds or (self.by_evals and book.units >= self.evals):
            return "budget"
        return ""

    def units(self, k: int, grad: bool) -> float:
        """Evaluation units of a query of ``k`` candidates."""
        return query_cost(k, grad, self.grad_cost)

    def refuses(self, book: _Book, units: float, seconds: float | None) -> bool:
        """Whether less than half of a query (``units``, and ``seconds`` as the last query of
        its shape took, ``None`` before the first) fits in what is left."""
        over = self.by_seconds and seconds is not None and (
            book.budget_used + 0.5 * seconds >= self.seconds)
        return over or (self.by_evals and book.units + 0.5 * units > self.evals)

    def scale(self) -> tuple[float, str]:
        """``(total, unit)`` of the progress meter."""
        if self.by_evals:
            return float(self.evals), "evals"
        if self.by_seconds:
            return float(self.seconds), "s"
        return float(self.max_queries), "queries"

    def shown(self, book: _Book) -> float:
        """How far the meter stands."""
        total, _ = self.scale()
        return (min(book.units, total) if self.by_evals else
                min(book.budget_used, total) if self.by_seconds else float(book.queries))


class Checkpoint:
    """``out/checkpoint_<label>.json``: the log and bookkeeping of a run (module docs,
    **checkpoints**).  ``path`` is ``None`` without ``out``; only a ``write`` checkpoint is
    written (every process reads it)."""

    def __init__(self, out, label: str, header: dict, write: bool = True):
        self.path = None if out is None else checkpoint_path(out, label)
        self.header, self.write = header, write

    def resume(self, method: Method, state, theta0: np.ndarray, seed: int):
        """``(state, book, log)`` replayed from the file, or ``None`` when there is none."""
        if self.path is None or not self.path.exists():
            return None
        ck = json.loads(self.path.read_text())
        for k in ("method", "seed"):
            if ck.get(k) != self.header[k]:
                raise ValueError(f"{self.path} was written with {k}={ck.get(k)!r}, this run "
                                 f"has {self.header[k]!r}")
        if not np.array_equal(_array(ck["theta0"]), theta0):
            raise ValueError(f"{self.path} was written from another theta0")
        log = ck["log"]
        state = _replay(method, state, log, int(seed))
        return state, _Book.from_json(ck["book"], theta0), log

    @property
    def active(self) -> bool:
        """Whether this run writes the file."""
        return self.path is not None and self.write

    def save(self, log: list, book: _Book) -> None:
        """Write the file atomically (nothing when not :attr:`active`)."""
        if not self.active:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, dumps({**self.header, "log": log, "book": book.to_json()}))


class Clock:
    """The run's wall seconds in the book: a resumed run's seconds plus this process's
    since the clock started; :meth:`tick` writes them."""

    def __init__(self, book: _Book):
        self.book, self.wall0, self.t0 = book, book.wall_seconds, time.perf_counter()

    def tick(self) -> None:
        self.book.wall_seconds = self.wall0 + time.perf_counter() - self.t0


class Validation:
    """Best-by-validation (module docs): when the incumbent is validated, and what a
    validation records in the book.

    The incumbent is validated when its training objective is finite, it is not the θ
    validated last, and ``every`` queries have passed since the last validation (or none
    has been, or it is the ``final`` one); a finite validation objective below the best
    makes it the best, anything else counts towards the patience (``book.stale``).  Its
    seconds are ``validation_seconds`` (the compile time in them ``compile_seconds``), not
    search time; ``agree`` makes every process
    take process 0's objective.
    """

    def __init__(self, evaluator: Evaluator, agree: Callable, every: int, clock: Clock):
        self.evaluator, self.agree, self.every, self.clock = evaluator, agree, every, clock

    def due(self, book: _Book, theta, train: float, final: bool = False) -> bool:
        return (math.isfinite(train)
                and (book.validated is None or not np.array_equal(theta, book.validated))
                and (final or book.last_val_query < 0
                     or book.queries - book.last_val_query >= self.every))

    def run(self, book: _Book, theta, train: float) -> None:
        c, t = compile_seconds_here(), time.perf_counter()
        v = float(self.agree(float(self.evaluator.validate(theta))))
        dt = time.perf_counter() - t
        dc = min(max(compile_seconds_here() - c, 0.0), dt)  # a first call compiles
        book.validation_seconds += dt - dc
        book.compile_seconds += dc
        book.validated, book.last_val_query = np.array(theta, dtype=float), book.queries
        if math.isfinite(v) and not v >= book.best_val:  # best_val NaN before the first
            book.best_theta, book.best_val, book.best_train = np.array(theta), v, train
            book.stale = 0
        else:
            book.stale += 1
        self.clock.tick()
        book.event("validate", train, v)

    def offer(self, book: _Book, theta, train: float, final: bool = False) -> None:
        """Validate the incumbent ``theta`` (training objective ``train``) if it is due."""
        if self.due(book, theta, train, final):
            self.run(book, theta, train)


def _one_process(value):
    """``agree`` of a single-process run: every decision is this process's."""
    return value


def run_method(method: Method, evaluator: Evaluator, theta0, *,
               budget_seconds: float = math.inf, budget_evals: float | None = None,
               grad_cost: float = GRAD_COST, seed: int = 0, max_queries: int | None = None,
               validate_every: int = 4, patience: int = 5, restarts: bool = False,
               checkpoint_every: int = 5, out: str | Path | None = None,
               resume: bool = False, progress: bool = True, meter=None,
               callback: Callable[[dict], None] | None = None,
               label: str | None = None, agree: Callable | None = None,
               write_checkpoint: bool = True) -> RunResult:
    """Run ``method`` on ``evaluator`` from ``theta0`` (module docs for the rules).

    Args:
        method: a :class:`~tuning.methods.Method`.
        evaluator: an :class:`~tuning.methods.Evaluator` of dimension ``d``.
        theta0: ``(d,)`` start.
        budget_seconds: search seconds, evaluator + method (``math.inf``: none; then set
            ``budget_evals`` or ``max_queries``).
        budget_evals: evaluation units (module docs; ``None``: none).  Deterministic.
        grad_cost: units of one candidate scored with its gradient.
        seed: the method's seed.
        max_queries: stop after this many queries in all (replayed ones included).
        validate_every: minimum queries between validations (4: two pathwise or smoothed
            iterations, four CMA-ES generations; a validation costs about one query).
        patience: validations in a row without improvement before stopping, or restarting
            (0: never).
        restarts: restart the method from the best validated θ on patience or ``done``
            while budget is left, instead of stopping.
        checkpoint_every: queries between checkpoints (with ``out``).
        out: folder of ``checkpoint_<label>.json`` (None: no checkpoint).
        resume: continue from the checkpoint if there is one (a missing file starts afresh).
        progress: show progress (``False``: nothing).
        meter: a progress meter (:mod:`tuning.progress`); default
            :func:`~tuning.progress.default_meter`.
        callback: ``callback(info)`` after each query; ``info`` holds ``query``, ``k``,
            ``grad``, ``train`` (incumbent), ``validation`` (best), ``evaluations``,
            ``seconds`` and the method's ``diagnostics``.  It may raise KeyboardInterrupt.
        label: names the checkpoint (default: the method's name).
        agree: in a multi-process run (``vntsmc tune --distributed``) every process runs
            the same method on the same global training batch and must take the same
            decisions; ``agree(value)`` returns process 0's value of each stop decision
            (the budget test reads each process's clock) and validation objective.
            ``None``: one process.
        write_checkpoint: write the checkpoint (``False`` on every process but 0; all read
            it on ``resume``).

    Returns:
        :class:`RunResult`.
    """
    theta0 = np.array(theta0, dtype=float).reshape(-1)
    if theta0.shape != (evaluator.dim,):
        raise ValueError(f"theta0 has {theta0.size} entries, the evaluator {evaluator.dim}")
    budget = Budget(budget_seconds, budget_evals, grad_cost, max_queries)
    if resume and out is None:
        raise ValueError("resume=True needs the checkpoint folder out")
    label = label or method.name
    agree = _one_process if agree is None else agree
    checkpoint = Checkpoint(out, label, {"format": FORMAT, "method": method.name,
                                         "label": label, "seed": int(seed),
                                         "theta0": to_json(theta0)}, write_checkpoint)
    state = method.init(theta0, seed)
    book, log = _Book(theta0), []
    if resume:
        state, book, log = checkpoint.resume(method, state, theta0, seed) or (state, book, log)
    clock = Clock(book)
    validation = Validation(evaluator, agree, validate_every, clock)
    compiled: set[tuple[int, bool, bool]] = set()
    cost: dict[tuple[int, bool, bool], float] = {}  # seconds of the last query of each shape
    if not progress:
        meter = default_meter(False)  # nothing, even where a meter was passed
    elif meter is None:
        meter = default_meter()
    total, unit = budget.scale()
    bar = meter.start(total, label, unit, budget.shown(book))
    stop, interrupted = "", False
    just_restarted = False
    try:
        while True:
            stop = ("done" if method.done(state) else budget.stop(book)
                    or ("patience" if patience and book.stale >= patience else ""))
            stop = agree(stop)
            if stop in ("patience", "done") and restarts and not just_restarted:
                r = book.restarts + 1
                state = method.init(book.best_theta.copy(), int(seed) + RESTART_SEED_STEP * r)
                log.append({"restart": r, "theta": to_json(book.best_theta)})
                book.restarts, book.stale, just_restarted, stop = r, 0, True, ""
                book.event("restart", book.last_train)
                continue
            if stop:
                break
            t = time.perf_counter()
            nxt, query = method.ask(state)
            ask_seconds = time.perf_counter() - t
            book.method_seconds += ask_seconds
            points = np.array(query.points, dtype=float)
            k, grad, per = points.shape[0], bool(query.grad), bool(query.per)
            units = budget.units(k, grad)
            over = budget.refuses(book, units, cost.get((k, grad, per)))
            if agree("budget" if over else "") == "budget":
                stop = "budget"  # less than half of this query would fit: do not start it
                break
            if points.shape != (k, evaluator.dim) or not np.all(np.isfinite(points)):
                raise RuntimeError(f"{method.name} asked for invalid points {points.shape}")
            query = Query(points, grad, per)
            own = per and hasattr(evaluator, "realizations")  # else the plain program answers
            if (k, grad, own) not in compiled:  # compilation is not search time
                book.compile_seconds += float(evaluator.compile(k, grad, per=True) if own
                                              else evaluator.compile(k, grad))
                compiled.add((k, grad, own))
            t_query = time.perf_counter()
            result = _evaluate(evaluator, query, book)
            t = time.perf_counter()
            state = method.tell(nxt, query, result)
            book.method_seconds += time.perf_counter() - t
            cost[(k, grad, per)] = ask_seconds + time.perf_counter() - t_query
            log.append(_entry(query, result))
            book.count(query, result, units)
            just_restarted = False
            clock.tick()
            theta, train = method.incumbent(state)
            if train < book.last_train:
                book.last_train = float(train)
                book.event("improve", float(train))
            validation.offer(book, theta, float(train))
            if checkpoint.active and book.queries % checkpoint_every == 0:
                checkpoint.save(log, book)
            bar.update(budget.shown(book) - bar.n)
            bar.set_postfix_str(f"train={train:.4g} val={book.best_val:.4g} "
                                f"evals={book.evaluations}", refresh=False)
            if callback is not None:
                diag = method.diagnostics(state) if method.diagnostics is not None else {}
                callback({"query": book.queries, "k": k, "grad": grad, "train": float(train),
                          "validation": book.best_val, "evaluations": book.evaluations,
                          "seconds": book.budget_used, "units": book.units,
                          "diagnostics": diag})
    except KeyboardInterrupt:
        stop, interrupted = "interrupted", True
    clock.tick()
    checkpoint.save(log, book)
    try:  # the end validation (not checkpointed); a second Ctrl-C skips it
        theta, train = method.incumbent(state)
        validation.offer(book, theta, float(train), final=True)
    except KeyboardInterrupt:
        interrupted, stop = True, "interrupted"
    bar.close()
    clock.tick()
    return RunResult(book.best_theta.copy(), book.best_val, book.best_train, book.evaluations,
                     book.queries, book.gradient_evaluations, book.compile_seconds,
                     book.eval_seconds, book.method_seconds, book.validation_seconds,
                     book.wall_seconds,
                     {k: list(v) for k, v in book.history.items()}, stop, interrupted,
                     book.skipped, method.name, method.uses_gradient, book.units,
                     book.restarts)
