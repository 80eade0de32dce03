"""Exported programs on disk (``vntsmc_jax.export_cache``, ``tuning.programs``).

A tuning program loaded from the cache computes the traced program's loss and gradient bit
for bit (float64); a change of anything in the key misses; a corrupt or foreign file, a
disabled cache and a program that cannot be described all fall back to tracing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning.evaluator import ProblemEvaluator
from tuning.objective import Weights
from tuning.parameterization import parameterize
from tuning.problem import TuningProblem
from tuning.programs import problem_parts
from vntsmc_jax import default_uncertainty, get_scenario, sample_realizations
from vntsmc_jax.export_cache import EXPORT_CACHE_ENV, compile_cached, export_dir

H = 0.01  # s, 20 samples


def _problem(cache, **kw):
    sc = get_scenario("arm")
    par = parameterize(sc.gains["AVNTSMC"], schedule={"knots": 2, "fields": ["lam", "d1"]},
                       horizon=H)
    unc = default_uncertainty(sc)
    real = sample_realizations(unc, jax.random.key(3), 2, sc)
    kw = {"weights": Weights(settle_time=0.0), **kw}
    return TuningProblem(sc, par, real, real, train_horizon=H, validate_horizon=H,
                         measurement_noise=unc.has_measurement_noise, export_cache=cache, **kw)


# The forward program (what the default searches, CMA-ES and random, call) in the default
# run; the gradient program, three compiles of about 15 s each on 2 cores, with -m slow.
@pytest.mark.parametrize("grad", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_a_loaded_tuning_program_computes_the_traced_one_bit_for_bit(tmp_path, grad):
    pb = _problem(tmp_path)
    ev = ProblemEvaluator(pb)
    pts = np.stack([ev.theta0, ev.theta0 + 0.05])
    ev.compile(2, grad)
    assert ev._compiled[(2, grad)].from_export_cache is False  # traced, then written
    assert len(list(tmp_path.glob("*.jaxexport"))) == 1

    def call(e):
        return e.value_and_grad(pts) if grad else (e.losses(pts),)

    written = call(ev)
    traced = ev._fns[grad].lower(jax.ShapeDtypeStruct(pts.shape, jnp.float64),
                                 pb.train).compile()(jnp.asarray(pts), pb.train)
    traced = traced if grad else (traced,)
    again = ProblemEvaluator(pb)  # a new evaluator: nothing in memory
    again.compile(2, grad)
    assert again._compiled[(2, grad)].from_export_cache is True
    loaded = call(again)
    for a, b, c in zip(written, traced, loaded, strict=True):
        assert np.asarray(a).dtype == np.float64 and np.all(np.isfinite(a))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(c), np.asarray(b))
    assert np.any(np.asarray(loaded[-1]) != np.asarray(loaded[-1])[:1])  # points differ
    if grad:
        assert np.any(np.asarray(loaded[1]) != 0)


def test_the_key_covers_the_problem():
    base = problem_parts(_problem(False))
    assert base is not None
    assert problem_parts(_problem(False, weights=Weights(settle_time=0.0, tracking=2e3))) != base
    sc = get_scenario("arm")
    pb = _problem(False)
    g = sc.gains["AVNTSMC"]
    pb.par = parameterize(g._replace(b1_0=2.0 * g.b1_0),
                          schedule={"knots": 2, "fields": ["lam", "d1"]}, horizon=H)
    assert problem_parts(pb) != base  # a fixed gain is a constant of the program
    pb.scenario = sc._replace(reference=lambda t: sc.reference(t))  # code outside the package
    assert problem_parts(pb) is None


class _Subclass(TuningProblem):
    def _per_realization(self, raw, real):
        loss, terms = super()._per_realization(raw, real)
        return 2.0 * loss, terms


def test_a_problem_subclass_outside_the_package_is_not_cached(tmp_path):
    pb = _problem(tmp_path)
    pb.__class__ = _Subclass
    assert problem_parts(pb) is None


def _program():
    def f(x, tree):
        return {"y": jnp.sin(x) * tree[0], "z": (tree[1] ** 2).sum()}

    return jax.jit(f)


def _args(n=3):
    return (jnp.linspace(0.0, 1.0, n), (jnp.float64(2.0), jnp.arange(4.0)))


def _run(d, parts=None, args=None, **kw):
    args = _args() if args is None else args
    p = compile_cached(_program(), args, name="test", parts={"v": 1} if parts is None else parts,
                       cache=d, **kw)
    out = p(*args)
    want = _program()(*args)
    np.testing.assert_array_equal(np.asarray(out["y"]), np.asarray(want["y"]))
    np.testing.assert_array_equal(np.asarray(out["z"]), np.asarray(want["z"]))
    return p.from_export_cache


def test_a_changed_key_misses(tmp_path):
    assert _run(tmp_path) is False
    assert _run(tmp_path) is True
    assert _run(tmp_path, parts={"v": 2}) is False  # another description
    assert _run(tmp_path, args=_args(5)) is False  # other shapes
    assert _run(tmp_path, args=(_args()[0].astype(jnp.float32), _args()[1])) is False
    assert len(list(tmp_path.glob("*.jaxexport"))) == 4
    assert _run(tmp_path, parts={"v": 2}) is True


@pytest.mark.parametrize("content", [b"", b"not a pickle", b"\x80\x04K\x01."])
def test_a_corrupt_file_falls_back_to_tracing(tmp_path, content):
    assert _run(tmp_path) is False
    (path,) = tmp_path.glob("*.jaxexport")
    path.write_bytes(content)
    assert _run(tmp_path) is False  # traced again, and the file rewritten
    assert _run(tmp_path) is True


def test_the_cache_can_be_turned_off(tmp_path, monkeypatch):
    p = compile_cached(_program(), _args(), name="test", parts=None, cache=tmp_path / "none")
    assert p.from_export_cache is None and not (tmp_path / "none").exists()
    assert compile_cached(_program(), _args(), name="test", parts={"v": 1},
                          cache=False).from_export_cache is None
    monkeypatch.setenv(EXPORT_CACHE_ENV, "off")
    assert export_dir(tmp_path) is None
    assert compile_cached(_program(), _args(), name="test", parts={"v": 1},
                          cache=tmp_path).from_export_cache is None


def test_the_test_run_has_a_cache_directory_of_its_own():
    """The root conftest points ``$VNTSMC_CACHE_DIR`` at a new folder for each test run
    (shared by its workers): no test reads what an earlier run or the user's jobs cached."""
    import os
    from pathlib import Path

    from vntsmc_cli._jax_setup import cache_dir

    d = cache_dir()
    assert d is not None and d.parent.name.startswith("vntsmc-test-cache-"), d
    assert (Path.home() / ".cache") not in d.parents
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ
    assert "VNTSMC_EXPORT_CACHE_DIR" not in os.environ
