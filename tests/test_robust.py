"""Counterexample-guided tuning (tuning.robust, vntsmc tune --robust) on tiny configurations."""

import json
from dataclasses import replace

import jax
import numpy as np
import pytest

from tuning.robust import RobustOptions, attack_units, run_robust
from tuning.run import setup
from vntsmc_jax.uncertainty import realization, uncertainty_box

OPTS = RobustOptions(rounds=2, plants=2, attack_evals=16.0, method="random")
BUDGET = 80.0


def _job(tmp_path, lost_error):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.1,
                               "weights": {"settle_time": 0.0}}))
    job = setup(config=cfg, train=2, validate=2, test=2, stress=2, seed=3)
    # lost_error decides what fails: 1e-9 rad, every plant; 1e9 rad, none
    job["scenario"] = job["scenario"]._replace(lost_error=lost_error)
    return job


def _run(job, seen=None):
    def cb(r, j):
        if seen is not None:
            seen[r] = j["problem"].train

    return run_robust(job, ("random",), job["evaluator"].theta0, budget_evals=BUDGET, seed=5,
                      options=OPTS, robustness=False, callback=cb)


@pytest.fixture(scope="module")
def failing(tmp_path_factory):
    job = _job(tmp_path_factory.mktemp("robust"), 1e-9)
    seen = {}
    rows, results, rec = _run(job, seen)
    return job, seen, rows, results, rec


def test_attack_plants_join_the_training_set_as_their_realizations(failing):
    job, seen, rows, results, rec = failing
    assert [rd["round"] for rd in rec["rounds"]] == [0, 1]
    a0 = rec["rounds"][0]["attack"]
    assert a0["failed"] and a0["worst_badness"] > 0
    added = [p for p in rec["plants"] if p["round"] == 0]
    assert 1 <= len(added) <= OPTS.plants
    base = job["problem"].train
    assert rec["rounds"][1]["train_rows"] == 2 + len(added)
    box = uncertainty_box(job["scenario"], job["uncertainty"], scale=OPTS.scale)
    for i, p in enumerate(added):
        want = realization(box, np.asarray(p["z"]))
        got = jax.tree.map(lambda v, i=i: v[2 + i], seen[1])
        for w, g in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(got),
                        strict=True):
            if jax.dtypes.issubdtype(w.dtype, jax.dtypes.prng_key):
                w, g = jax.random.key_data(w), jax.random.key_data(g)
            np.testing.assert_array_equal(np.asarray(w), np.asarray(g))
    # the original rows come first, unchanged
    for b, g in zip(jax.tree_util.tree_leaves(base), jax.tree_util.tree_leaves(seen[1]),
                    strict=True):
        if jax.dtypes.issubdtype(b.dtype, jax.dtypes.prng_key):
            b, g = jax.random.key_data(b), jax.random.key_data(g)
        np.testing.assert_array_equal(np.asarray(b), np.asarray(g)[:2])
    # the budget: searches and attacks together within it, attacks charged honestly
    cost = attack_units(16.0, attack_horizon=0.1, train_horizon=0.05, train_rows=2)
    assert rec["attack_units_per_round"] == pytest.approx(cost)
    searched = sum(rd["search_units"] for rd in rec["rounds"])
    attacked = sum(1 for rd in rec["rounds"] if "attack" in rd)
    assert attacked == len(rec["rounds"])  # every search is followed by its attack
    assert rec["units"] == pytest.approx(searched + attacked * cost)
    # within the budget, up to half of the last query (8 candidates on 2 + added rows)
    assert rec["units"] <= BUDGET + 0.5 * 8 * rec["rounds"][-1]["train_rows"] / 2 + 1e-9
    assert rows["random"]["units"] == pytest.approx(searched)
    assert rows["random"]["evaluations"] > 0


def test_same_seed_same_result(failing, tmp_path):
    job, _, rows, results, rec = failing
    rows2, results2, rec2 = _run(_job(tmp_path, 1e-9))
    np.testing.assert_array_equal(results["random"].theta, results2["random"].theta)
    assert [p["z"] for p in rec["plants"]] == [p["z"] for p in rec2["plants"]]
    assert rows["random"]["validation"] == rows2["random"]["validation"]


def test_a_clean_attack_ends_the_adding_and_the_rest_of_the_budget_is_searched(tmp_path):
    job = _job(tmp_path, 1e9)
    rows, results, rec = _run(job)
    assert rec["stop"] == "clean" and rec["clean_round"] == 0
    # round 0's attack was clean: round 1 searches with what is left, then is attacked
    assert [rd["after_clean"] for rd in rec["rounds"]] == [False, True]
    assert all(not rd["attack"]["failed"] for rd in rec["rounds"])
    assert rec["plants"] == [] and rec["rounds"][1]["train_rows"] == 2
    cost = rec["attack_units_per_round"]
    planned = BUDGET - rec["rounds"][0]["search_units"] - 2 * cost
    assert rec["rounds"][1]["search_units"] >= planned - 0.5 * 8  # the driver's last half query
    # the budget is spent (to within half a query of 8 candidates on the 2 rows)
    assert abs(rec["units"] - BUDGET) <= 0.5 * 8 + 1e-9
    assert rows["random"]["units"] == pytest.approx(
        sum(rd["search_units"] for rd in rec["rounds"]))
    assert rows["random"]["units"] > rec["rounds"][0]["search_units"]
    assert np.isfinite(rows["random"]["test_objective"])


def test_a_clean_attack_is_the_last_round_when_nothing_is_left(tmp_path):
    job = _job(tmp_path, 1e9)
    rows, results, rec = run_robust(job, ("random",), job["evaluator"].theta0,
                                    budget_evals=BUDGET, seed=5, robustness=False,
                                    options=OPTS._replace(rounds=1))
    assert rec["stop"] == "clean" and rec["clean_round"] == 0 and len(rec["rounds"]) == 1
    assert abs(rec["units"] - BUDGET) <= 0.5 * 8 + 1e-9


def test_a_budget_that_cannot_pay_for_a_search_and_its_attack_is_refused(tmp_path):
    job = _job(tmp_path, 1e9)
    cost = attack_units(OPTS.attack_evals, attack_horizon=0.1, train_horizon=0.05, train_rows=2)
    with pytest.raises(ValueError, match="cannot pay for one search"):
        run_robust(job, ("random",), job["evaluator"].theta0, budget_evals=cost + 1.0, seed=5,
                   options=OPTS)


def test_options_are_checked():
    with pytest.raises(ValueError, match="rounds"):
        RobustOptions(rounds=0).check()
    with pytest.raises(ValueError, match="scale"):
        RobustOptions(scale=-1.0).check()
    with pytest.raises(ValueError, match="attack method"):
        RobustOptions(method="annealing").check()


def test_robust_flags_reach_the_job_spec():
    """The command line's robust flags fill the job's spec (what the slow end-to-end run
    below, and the library tests above, then exercise)."""
    from vntsmc_cli import build_parser
    from vntsmc_cli.tune import spec

    args = build_parser().parse_args([
        "tune", "--robust", "--budget-evals", "120", "--form", "both", "--method", "random",
        "--schedule-method", "prox-linear", "--robust-rounds", "3", "--robust-plants", "1",
        "--robust-attack-evals", "48", "--robust-scale", "1.25",
        "--robust-attack-method", "cmaes", "--final-attack-evals", "32",
        "--final-attack-method", "gradient"])
    sp = spec(args)
    assert sp.robust and sp.budget_evals == 120 and sp.schedule_method == "prox-linear"
    assert (sp.robust_rounds, sp.robust_plants, sp.robust_attack_evals, sp.robust_scale,
            sp.robust_attack_method) == (3, 1, 48.0, 1.25, "cmaes")
    assert (sp.final_attack_evals, sp.final_attack_method) == (32.0, "gradient")
    from vntsmc_cli.jobs.robust_report import options

    opts = options(sp)
    assert (opts.rounds, opts.plants, opts.attack_evals, opts.scale, opts.method) == (
        3, 1, 48.0, 1.25, "cmaes")
    assert options(replace(sp, robust_scale=None)).scale == sp.stress_factor


@pytest.mark.slow  # the default run's time on a fresh machine: the rounds are run and
# checked by the clean-attack tests above
def test_robust_job_writes_the_rounds(tmp_path):
    """``vntsmc tune --robust``'s job on a tiny constant-gain problem: the rounds, their
    attacks and the final attack in ``summary.json`` and ``report.md``."""
    from vntsmc_cli.jobs.tune import run_tuning

    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.1,
                               "weights": {"settle_time": 0.0}}))
    out = tmp_path / "run"
    run_tuning(robust=True, config=str(cfg), train=2, validate=2, test=2, stress=2,
               form="constant", method="random", budget_evals=60, robust_rounds=2,
               robust_attack_evals=16.0, robust_attack_method="random",
               final_attack_evals=16.0, figures=False, progress=False, out=out)
    s = json.loads((out / "summary.json").read_text())
    rec = s["robust"]["stages"]["constant"]
    assert len(rec["rounds"]) >= 1 and rec["rounds"][0]["attack"]["method"] == "random"
    assert rec["stop"] in ("clean", "budget", "rounds")
    assert s["methods"]["random"]["evaluations"] > 0, sorted(s["methods"])
    assert s["final_attack"]["evals"] == pytest.approx(16.0)
    text = (out / "report.md").read_text()
    assert "Counterexample-guided tuning" in text and "Final attack" in text


# Both stages through the command line, prox-linear (its per-realization Jacobian program)
# inside the loop: about 20 programs to compile, ~90 s on 2 cores; the two tests above and
# the library tests cover its parts in the default run.
@pytest.mark.slow
def test_cli_flag_runs_end_to_end_and_writes_the_rounds(tmp_path):
    from vntsmc_cli import main

    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.1,
                               "weights": {"settle_time": 0.0}}))
    out = tmp_path / "run"
    rc = main(["tune", "--robust", "--config", str(cfg), "--train", "2", "--validate", "2",
               "--test", "2", "--stress", "2", "--form", "both", "--method", "random",
               "--schedule-method", "prox-linear", "--budget-evals", "120",
               "--constant-share", "0.5",
               "--robust-rounds", "2", "--robust-attack-evals", "16",
               "--robust-attack-method", "random",  # the gradient attack: test_attack.py
               "--final-attack-evals", "16", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["budget"]["constant"]["methods"] == ["random"]
    assert s["config"]["budget"]["schedule"]["methods"] == ["prox-linear"]
    for stage in ("constant", "schedule"):
        rec = s["robust"]["stages"][stage]
        assert len(rec["rounds"]) >= 1 and "attack" in rec["rounds"][0]
        assert rec["stop"] in ("clean", "budget", "rounds")
    rec = s["robust"]["stages"]["schedule"]
    assert rec["rounds"][0]["methods"]["prox-linear"]["units"] > 0
    assert s["methods"]["schedule:prox-linear"]["evaluations"] > 0
    assert s["final_attack"]["evals"] == pytest.approx(16.0)
    assert rec["rounds"][0]["attack"]["method"] == "random"  # the flag reached the loop
    text = (out / "report.md").read_text()
    assert "Counterexample-guided tuning" in text and "Final attack" in text


def test_bad_robust_input_is_refused_before_work(tmp_path):
    from vntsmc_cli.jobs.tune import run_tuning

    with pytest.raises(ValueError, match="--final-attack-evals"):
        run_tuning(out=tmp_path / "a", final_attack_evals=-1.0, progress=False)
    with pytest.raises(ValueError, match="evaluation budget"):
        run_tuning(out=tmp_path / "b", robust=True, budget_seconds=5.0, progress=False)
    with pytest.raises(ValueError, match="rounds"):
        run_tuning(out=tmp_path / "c", robust=True, robust_rounds=0, progress=False)
    with pytest.raises(ValueError, match="--robust-attack-method must be one of"):
        run_tuning(out=tmp_path / "e", robust=True, robust_attack_method="sgd", progress=False)
    with pytest.raises(ValueError, match="unknown method"):
        run_tuning(out=tmp_path / "d", robust=True, schedule_method="annealing",
                   progress=False)
    assert not (tmp_path / "a" / "widened_raw.json").exists()
    assert not (tmp_path / "d").exists()
