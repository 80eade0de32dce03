"""The tuning driver on a fake evaluator: budget, compilation, validation, checkpoints."""

import json
import math
import time

import numpy as np
import pytest

import tuning.driver as driver_module
from tuning.driver import ReplayError, checkpoint_path, run_method
from tuning.methods import METHODS, pathwise, random_search


class Fake:
    """10-D quadratic evaluator with knobs.

    Args:
        sleep: seconds each ``losses`` / ``value_and_grad`` call sleeps.
        compile_sleep: seconds each ``compile`` call sleeps (and returns).
        nan_calls: 1-based evaluation calls answered with NaN everywhere.
        interrupt_call: the evaluation call that raises KeyboardInterrupt.
        validations: scripted validation values (then the training loss + 1).
    """

    dim = 10

    def __init__(self, sleep=0.0, compile_sleep=0.0, nan_calls=(), interrupt_call=None,
                 validations=(), clock=None):
        self.sleep, self.compile_sleep, self.clock = sleep, compile_sleep, clock
        self.nan_calls, self.interrupt_call = set(nan_calls), interrupt_call
        self.validations = list(validations)
        self.calls, self.compiled, self.validated, self.longest = 0, [], [], 0.0
        self.center = np.linspace(0.5, 1.5, 10)

    def f(self, p):
        return np.sum((p - self.center) ** 2, axis=-1)

    def _call(self, points, grad):
        self.calls += 1
        if self.calls == self.interrupt_call:
            raise KeyboardInterrupt
        if self.sleep:
            now = time.perf_counter if self.clock is None else self.clock.perf_counter
            t = now()
            self._wait(self.sleep)
            self.longest = max(self.longest, now() - t)
        f, g = self.f(points), 2 * (points - self.center)
        if self.calls in self.nan_calls:
            f, g = np.full_like(f, np.nan), np.full_like(g, np.nan)
        return (f, g) if grad else f

    def losses(self, points):
        return self._call(points, False)

    def value_and_grad(self, points):
        return self._call(points, True)

    def validate(self, point):
        self.validated.append(np.array(point))
        i = len(self.validated) - 1
        return self.validations[i] if i < len(self.validations) else float(self.f(point)) + 1

    def compile(self, k, grad):
        self.compiled.append((k, grad))
        self._wait(self.compile_sleep)
        return self.compile_sleep

    def _wait(self, seconds):
        if self.clock is None:
            time.sleep(seconds)
        else:
            self.clock.advance(seconds)


class VirtualClock:
    """A ``time`` stand-in for the driver: seconds pass only when :class:`Fake` waits, so
    a wall-clock budget test does not depend on the machine's load."""

    def __init__(self):
        self.now = 0.0

    def perf_counter(self):
        return self.now

    def advance(self, seconds):
        self.now += seconds


THETA0 = np.zeros(10)
TIMING = ("seconds", "wall")


def _interrupt_at(n):
    def callback(info):
        if info["query"] == n:
            raise KeyboardInterrupt

    return callback


def _same_run(a, b):
    np.testing.assert_array_equal(a.theta, b.theta)
    assert (a.validation, a.train, a.evaluations, a.queries, a.gradient_evaluations, a.skipped,
            a.stop) == (b.validation, b.train, b.evaluations, b.queries, b.gradient_evaluations,
                        b.skipped, b.stop)
    for k in a.history:
        if k not in TIMING:
            np.testing.assert_array_equal(np.array(a.history[k]), np.array(b.history[k]), k)


#: Methods that reach the minimum of :class:`Fake`'s quadratic (to 1e-6) in fewer queries
#: than the budget test's 20, and then say they are done: the prox-linear step on one
#: realization is a gradient step whose length adapts to the curvature.
CONVERGE_ON_THE_QUADRATIC = ("prox-linear",)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_budget_respected_and_compile_time_excluded(name, monkeypatch):
    """Evaluation stops at the budget (no query starts with less than half of it left, a
    started one completes); each (K, grad) shape is compiled once, before its first query,
    and its time is reported, not budgeted.  The driver reads a virtual clock that only the
    evaluator advances (its ask/tell take no time), so the bounds hold under any load."""
    clock = VirtualClock()
    monkeypatch.setattr(driver_module, "time", clock)
    ev = Fake(sleep=0.004, compile_sleep=0.03, clock=clock)
    r = run_method(METHODS[name](), ev, THETA0, budget_seconds=0.08, progress=False)
    assert r.method_seconds == 0.0
    assert not r.interrupted
    if r.stop == "done":  # converged on the quadratic within the budget
        assert name in CONVERGE_ON_THE_QUADRATIC and r.train < 1e-6
    else:
        assert r.stop == "budget"
        assert 0.08 - ev.longest - 0.01 <= r.eval_seconds + r.method_seconds
    assert r.eval_seconds + r.method_seconds <= 0.08 + ev.longest
    assert r.queries <= 0.08 / 0.004 + 1
    assert len(ev.compiled) == len(set(ev.compiled)) >= 1
    assert r.compile_seconds == pytest.approx(0.03 * len(ev.compiled))
    assert r.eval_seconds <= r.queries * ev.longest + 0.02  # no compile time in it
    assert r.wall_seconds >= r.compile_seconds + r.eval_seconds
    assert r.method == name and r.uses_gradient == METHODS[name]().uses_gradient
    assert (r.gradient_evaluations > 0) == r.uses_gradient
    assert np.isfinite(r.validation) and r.validation == min(
        v for v in r.history["validation"] if not math.isnan(v))


@pytest.mark.parametrize("name", sorted(METHODS))
def test_resume_after_interrupt_equals_uninterrupted(name, tmp_path):
    """Ctrl-C at query 9 (callback), resume: the same end as a run of 24 queries in one go."""
    kw = dict(budget_seconds=math.inf, max_queries=24, validate_every=3, progress=False)
    whole = run_method(METHODS[name](), Fake(), THETA0, out=tmp_path / "a", **kw)
    cut = run_method(METHODS[name](), Fake(), THETA0, out=tmp_path / "b",
                     callback=_interrupt_at(9), **kw)
    assert cut.interrupted and cut.stop == "interrupted" and cut.queries == 9
    ck = json.loads(checkpoint_path(tmp_path / "b", name).read_text())
    assert len(ck["log"]) == 9
    again = run_method(METHODS[name](), Fake(), THETA0, out=tmp_path / "b", resume=True, **kw)
    assert not again.interrupted
    _same_run(whole, again)


def test_interrupt_in_the_evaluator_keeps_the_best_and_writes_the_checkpoint(tmp_path):
    ev = Fake(interrupt_call=8)
    r = run_method(pathwise(), ev, THETA0, budget_seconds=math.inf, max_queries=50,
                   validate_every=2, out=tmp_path, progress=False)
    assert r.interrupted and r.stop == "interrupted" and r.queries == 7
    assert np.isfinite(r.validation) and r.validation < Fake().f(THETA0) + 1
    assert any(np.array_equal(r.theta, v) for v in ev.validated)
    ck = json.loads(checkpoint_path(tmp_path, "gradient").read_text())
    assert len(ck["log"]) == 7 and ck["method"] == "gradient"
    again = run_method(pathwise(), Fake(), THETA0, budget_seconds=math.inf, max_queries=50,
                       validate_every=2, out=tmp_path, resume=True, progress=False)
    whole = run_method(pathwise(), Fake(), THETA0, budget_seconds=math.inf, max_queries=50,
                       validate_every=2, progress=False)
    _same_run(whole, again)


@pytest.mark.parametrize("name", ["random", "cmaes", "gradient", "alpha", "hybrid"])
def test_non_finite_results_are_skipped(name):
    r = run_method(METHODS[name](), Fake(nan_calls={1, 2, 5}), THETA0, budget_seconds=math.inf,
                   max_queries=20, progress=False)
    assert r.skipped == 3 and r.queries == 20
    assert np.all(np.isfinite(r.theta)) and np.isfinite(r.validation) and np.isfinite(r.train)
    assert r.train < Fake().f(THETA0)


def test_best_by_validation_and_patience():
    """The lowest validation wins although training kept improving; 3 validations without
    improvement stop the run."""
    ev = Fake(validations=[5.0, 1.0, 3.0, 4.0, 6.0, 0.5])
    r = run_method(pathwise(), ev, THETA0, budget_seconds=math.inf, max_queries=100,
                   validate_every=2, patience=3, progress=False)
    assert r.stop == "patience" and len(ev.validated) == 5
    np.testing.assert_array_equal(r.theta, ev.validated[1])
    assert r.validation == 1.0 and r.train == pytest.approx(ev.f(ev.validated[1]))
    vals = [v for e, v in zip(r.history["event"], r.history["validation"], strict=True)
            if e == "validate"]
    assert vals == [5.0, 1.0, 3.0, 4.0, 6.0]
    trains = [t for e, t in zip(r.history["event"], r.history["train"], strict=True)
              if e == "improve"]
    assert trains[-1] < r.train  # training disagrees: its best came later
    assert np.all(np.diff(r.history["seconds"]) >= 0)


def test_checkpoint_is_strict_json_without_pickle(tmp_path):
    r = run_method(random_search(), Fake(nan_calls={2}), THETA0, budget_seconds=math.inf,
                   max_queries=7, out=tmp_path, label="rs/seed 0", progress=False)
    path = checkpoint_path(tmp_path, "rs/seed 0")
    assert path.name == "checkpoint_rs_seed_0.json" and not list(tmp_path.glob("*.tmp"))
    raw = path.read_bytes()
    assert raw.startswith(b"{") and b"\x80" not in raw  # no pickle stream

    def strict(x):
        raise ValueError(f"non-standard JSON constant {x}")

    ck = json.loads(raw.decode("utf-8"), parse_constant=strict)
    assert ck["method"] == "random" and ck["seed"] == 0 and ck["theta0"] == [0.0] * 10
    assert len(ck["log"]) == 7 and ck["log"][1]["losses"] == [None] * 8  # NaN -> null
    assert ck["book"]["queries"] == 7
    # the end validation (here the best) is not checkpointed: a continued run redoes it
    assert r.history["event"][-1] == "validate" and r.history["validation"][-1] == r.validation
    assert ck["book"]["history"]["event"] == r.history["event"][:-1]
    assert ck["book"]["best_val"] == min(ck["book"]["history"]["validation"][i]
                                         for i, e in enumerate(r.history["event"][:-1])
                                         if e == "validate")
    assert set(ck["log"][0]) == {"points", "grad", "losses", "grads"}


def test_replay_mismatch_raises_a_clear_error(tmp_path):
    kw = dict(budget_seconds=math.inf, max_queries=5, out=tmp_path, progress=False)
    run_method(random_search(sigma=0.3), Fake(), THETA0, **kw)
    with pytest.raises(ReplayError, match="diverged at query 1 of 5"):
        run_method(random_search(sigma=0.5), Fake(), THETA0, resume=True, **kw)
    with pytest.raises(ValueError, match="seed"):
        run_method(random_search(), Fake(), THETA0, resume=True, seed=1, **kw)
    with pytest.raises(ValueError, match="method"):
        run_method(pathwise(), Fake(), THETA0, resume=True, label="random", **kw)
    with pytest.raises(ValueError, match="needs the checkpoint folder"):
        run_method(pathwise(), Fake(), THETA0, budget_seconds=1.0, resume=True)


def test_done_progress_and_callback(capsys):
    r = run_method(pathwise(), Fake(), THETA0, budget_seconds=30.0, max_queries=1000,
                   patience=0, label="gradient-bar")
    assert r.stop == "done" and r.queries < 1000 and r.train < 1e-4
    assert "gradient-bar" in capsys.readouterr().err
    seen = []
    r = run_method(METHODS["alpha"](), Fake(), THETA0, budget_seconds=math.inf, max_queries=6,
                   callback=seen.append, progress=False)
    assert [i["query"] for i in seen] == list(range(1, 7))
    assert 0 <= seen[0]["diagnostics"]["alpha"] <= 1 and seen[-1]["evaluations"] == r.evaluations
    quiet = run_method(random_search(), Fake(), THETA0, budget_seconds=math.inf, max_queries=3,
                       progress=False)
    assert quiet.queries == 3 and capsys.readouterr().err == ""


class CompilingValidation(Fake):
    """A validation whose first call compiles a JAX program (as the tuner's does)."""

    def validate(self, point):
        import jax
        import jax.numpy as jnp

        if not hasattr(self, "_program"):
            self._program = jax.jit(lambda x: jnp.sum(jnp.cumsum(jnp.sin(x)) ** 2))
        t = time.perf_counter()
        out = float(self._program(jnp.asarray(point)))
        self.validation_wall = getattr(self, "validation_wall", 0.0) + time.perf_counter() - t
        return out


def test_compile_time_inside_a_validation_counts_as_compile_time():
    """The first validation compiles its program: that time goes to ``compile_seconds``
    (as JAX's monitoring events measure it), the rest to ``validation_seconds``."""
    from tuning.driver import compile_seconds_here

    ev = CompilingValidation()
    c0 = compile_seconds_here()
    r = run_method(random_search(), ev, THETA0, budget_evals=40, progress=False)
    compiled = compile_seconds_here() - c0  # everything this thread compiled in the run
    assert compiled > 0  # the validation program was traced and compiled
    assert r.compile_seconds == pytest.approx(compiled, rel=1e-9, abs=1e-12)
    assert r.validation_seconds + r.compile_seconds == pytest.approx(
        ev.validation_wall, rel=0.05, abs=0.05)
    assert 0 <= r.validation_seconds < ev.validation_wall
