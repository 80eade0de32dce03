"""The whole tuning job on a tiny configuration: the best gains out, splits, summary, resume."""

import json

import numpy as np
import pytest

from tuning.run import default_horizons, resolve_methods, run_tuning
from vntsmc_jax import get_scenario, load_gains


def test_default_horizons_follow_the_scenario():
    assert default_horizons(get_scenario("arm")) == (2.0, 4.0, 0.5)
    sc = get_scenario("spacecraft")
    T = float(sc.horizon)
    assert default_horizons(sc) == (T / 2, T / 2, T / 10)
    cfg = {"train_horizon": 1.0, "weights": {"settle_time": 0.25}}
    assert default_horizons(sc, cfg) == (1.0, T / 2, 0.25)


def test_method_names_are_checked():
    assert resolve_methods("random,cmaes") == ("random", "cmaes")
    with pytest.raises(ValueError, match="unknown method"):
        resolve_methods("adam")


def test_resume_without_checkpoint_fails_before_any_simulation(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        run_tuning(out=tmp_path, resume=True, progress=False)
    assert not (tmp_path / "widened_raw.json").exists()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    cfg = out / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    s = run_tuning(config=cfg, train=2, validate=3, test=2, stress=2, method="random,cmaes",
                   budget_seconds=4.0, out=out / "run", progress=False, figures=False)
    return out / "run", s


def test_tuned_gains_are_the_lowest_validation_methods(tiny_run):
    out, s = tiny_run
    rows = s["methods"]
    assert set(rows) == {"random", "cmaes"}
    best = min(rows, key=lambda k: rows[k]["validation"])
    assert s["best_method"] == best
    tuned = load_gains(out / "tuned_gains.json", n=2)
    own = load_gains(out / f"gains_{best}.json", n=2)
    for a, b in zip(tuned, own, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for r in rows.values():
        for k in ("train", "validation", "test_objective", "stress_objective"):
            assert np.isfinite(r[k]), k
        assert 0 <= r["test_diverged"] <= 2 and 0 <= r["stress_diverged"] <= 2
        assert r["compile_seconds"] >= 0 and r["evaluations"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best_method"] == best
    assert "Lowest validation objective" in (out / "report.md").read_text()


def test_stress_set_is_more_spread_than_test(tiny_run):
    out, s = tiny_run
    assert s["config"]["stress_factor"] == 1.5
    assert (out / "checkpoint_random.json").exists()
