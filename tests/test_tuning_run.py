"""The whole tuning job on a tiny configuration: the best gains out, splits, summary, resume."""

import json
import re
import shutil

import jax
import numpy as np
import pytest

from test_finished_runs import snapshot

from tuning.run import default_horizons, resolve_methods
from vntsmc_cli import build_parser
from vntsmc_cli.jobs.outdir import FinishedRunError
from vntsmc_cli.jobs.specs import CONSTANT_SHARE, TUNE_TRAIN
from vntsmc_cli.jobs.tune import run_tuning
from vntsmc_cli.tune import spec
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


#: The tiny job of this file's checks: constant gains, then a 2-knot schedule from them.
TINY = dict(train=2, validate=2, test=2, stress=2, budget_evals=48, constant_share=0.5,
            progress=False, figures=False, final_attack_evals=0,  # the attack: test_robust.py
            schedule={"knots": 2, "variable": "time", "fields": ("lam",)}, form="both")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    cfg = out / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.04, "validate_horizon": 0.08,
                               "weights": {"settle_time": 0.0}}))
    s = run_tuning(config=cfg, out=out / "run", **TINY)
    return out / "run", s


def test_tuned_gains_are_the_lowest_validation_methods(tiny_run):
    out, s = tiny_run
    rows = s["methods"]
    assert set(rows) == {"constant:random", "schedule:cmaes"}
    best = min(rows, key=lambda k: rows[k]["validation"])
    assert s["best_method"] == best
    tuned = load_gains(out / "tuned_gains.json", n=2)
    own = load_gains(out / f"gains_{best.replace(':', '_')}.json", n=2)
    assert type(tuned) is type(own)
    for a, b in zip(jax.tree.leaves(tuned), jax.tree.leaves(own), strict=True):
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
    assert (out / "checkpoint_constant_random.json").exists()


def test_a_finished_run_is_not_replaced_without_overwrite(tiny_run):
    out, _ = tiny_run
    before = snapshot(out)
    for resume in (False, True):  # --resume continues an unfinished run, not a finished one
        with pytest.raises(FinishedRunError, match=f"{re.escape(str(out))}.*--overwrite"):
            run_tuning(out=out, resume=resume, progress=False, figures=False)
    assert snapshot(out) == before


def test_the_default_budget_is_reproducible_and_both_forms_are_tuned(tiny_run, tmp_path):
    """The same command and seed again, with ``overwrite`` into a copy of the finished
    run's folder: byte-identical gains files (an evaluation budget); constant gains, then
    a schedule from them; failures and the horizon check reported."""
    first, a = tiny_run
    again = tmp_path / "again"
    shutil.copytree(first, again)
    before = snapshot(again)
    run_tuning(config=first.parent / "cfg.json", out=again, overwrite=True, **TINY)
    after, ref = snapshot(again), snapshot(first)
    for f in ("tuned_gains.json", "constant_gains.json"):
        assert after[f][0] == ref[f][0], f  # the same bytes
    assert after["summary.json"][1] > before["summary.json"][1]  # written again
    assert a["config"]["reproducible"] and a["config"]["budget_evals"] == 48
    assert a["config"]["constant_share"] == 0.5
    assert a["config"]["budget"]["constant"]["evals_per_method"] == 24
    assert a["config"]["budget"]["schedule"]["evals_per_method"] == 24
    for r in a["methods"].values():
        assert r["test_failed"] == r["test_diverged"] + r["test_lost"]
        assert r["stop"] == "budget" and "restarts" in r["stop_rule"]
    assert a["best_form"] in ("constant", "schedule")
    h = a["horizon_check"]
    assert h["train_horizon"] == 0.04 and len(h["ratio"]) == 2


def test_bad_budgets_and_forms_name_the_option(tmp_path):
    with pytest.raises(ValueError, match="--budget-evals"):
        run_tuning(out=tmp_path, budget_evals=float("nan"), progress=False)
    with pytest.raises(ValueError, match="--budget-seconds"):
        run_tuning(out=tmp_path, budget_seconds=-1, progress=False)
    with pytest.raises(ValueError, match="--final-attack-method must be one of gradient"):
        run_tuning(out=tmp_path, final_attack_method="sgd", progress=False)
    with pytest.raises(ValueError, match="--form"):
        run_tuning(out=tmp_path, form="sometimes", progress=False)
    with pytest.raises(ValueError, match="--stress-factor"):
        run_tuning(out=tmp_path, stress_factor=-1, progress=False)
    for share in (0, 1, float("nan")):
        with pytest.raises(ValueError, match="--constant-share"):
            run_tuning(out=tmp_path, constant_share=share, progress=False)
    assert not any(tmp_path.iterdir())  # refused before any work


def test_the_constant_share_and_train_flags_reach_the_spec():
    parse = build_parser().parse_args
    assert spec(parse(["tune"])).constant_share == CONSTANT_SHARE
    assert spec(parse(["tune"])).train == TUNE_TRAIN  # the tuning job's own default
    assert spec(parse(["tune", "--train", "16"])).train == 16
    assert spec(parse(["tune", "--constant-share", "0.1"])).constant_share == 0.1
