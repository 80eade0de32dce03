"""``train_scale`` (``vntsmc tune --train-scale``): the training set's spreads times a factor,
the other sets as they were; the horizon check's windows."""

import jax
import numpy as np
import pytest

from tuning.run import setup
from vntsmc_jax import get_scenario
from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations, scale_uncertainty


def _leaves(r):
    return [np.asarray(jax.random.key_data(v) if jax.dtypes.issubdtype(v.dtype,
                                                                        jax.dtypes.prng_key)
                       else v) for v in jax.tree_util.tree_leaves(r)]


def _equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(b), strict=True))


def test_train_scale_draws_the_training_set_from_the_inflated_model_only():
    kw = dict(train=3, validate=2, test=2, stress=2, seed=4)
    base, wide = setup(**kw)["splits"], setup(train_scale=1.25, **kw)["splits"]
    for which in ("validate", "test", "stress"):
        assert _equal(getattr(base, which), getattr(wide, which)), which
    assert not _equal(base.train, wide.train)
    sc = get_scenario("arm")
    want = sample_realizations(scale_uncertainty(default_uncertainty(sc), 1.25),
                               jax.random.fold_in(jax.random.key(4), 1), 3, sc)
    assert _equal(wide.train, want)
    # the same draws pushed outward: the true parameters move away from the nominal ones
    nominal = np.asarray(sc.true_params.k4 if hasattr(sc.true_params, "k4") else 0.0)
    d0 = np.abs(np.asarray(base.train.true_params.k4) - nominal)
    d1 = np.abs(np.asarray(wide.train.true_params.k4) - nominal)
    assert np.all(d1 >= d0) and np.any(d1 > d0)


def test_a_config_train_uncertainty_draws_the_training_set_from_that_model_only(tmp_path):
    """The config's ``train_uncertainty`` (here the shipped screen's: the stress model's
    initial-state spreads, the rest the arm's default) is the training set's model; the
    other sets keep ``uncertainty``; ``train_scale`` then scales it."""
    import json
    from pathlib import Path

    from tuning.run import load_config, uncertainty_of
    from vntsmc_cli.jobs.report import training_model
    from vntsmc_jax.uncertainty import uncertainty_from_dict

    sc = get_scenario("arm")
    path = Path(__file__).parents[1] / "benchmarks" / "configs" / "train_x0_stress.json"
    table = json.loads(path.read_text())["train_uncertainty"]
    tu = uncertainty_from_dict(table, sc)
    d = default_uncertainty(sc)
    assert tu._replace(x1_spread=d.x1_spread, x2_spread=d.x2_spread) == d
    assert np.allclose(tu.x1_spread, scale_uncertainty(d, 1.5).x1_spread)
    assert uncertainty_of(load_config(path), sc, "train_uncertainty") == tu
    kw = dict(train=3, validate=2, test=2, stress=2, seed=4)
    base, other = setup(**kw)["splits"], setup(config=path, **kw)["splits"]
    for which in ("validate", "test", "stress"):
        assert _equal(getattr(base, which), getattr(other, which)), which
    key = jax.random.fold_in(jax.random.key(4), 1)
    assert _equal(other.train, sample_realizations(tu, key, 3, sc))
    # the same draws, their initial states pushed outward, the plants unchanged
    assert _equal(other.train.true_params, base.train.true_params)
    assert np.allclose(np.asarray(other.train.x0.x1) - np.asarray(sc.x0.x1),
                       1.5 * (np.asarray(base.train.x0.x1) - np.asarray(sc.x0.x1)))
    both = setup(config=path, train_scale=1.25, **kw)["splits"]
    assert _equal(both.train, sample_realizations(scale_uncertainty(tu, 1.25), key, 3, sc))
    assert training_model({"train_scale": 1.0,
                           "tuning_config": load_config(path)}) == (
        "the config's train_uncertainty")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"train_uncertainty": 3}))
    with pytest.raises(ValueError, match="'train_uncertainty' must be a file name"):
        load_config(bad)
    noisy = tmp_path / "noisy.json"
    noisy.write_text(json.dumps({"train_uncertainty": {
        **table, "measurement_noise": {"x1_std": [1e-3, 1e-3]}}}))
    with pytest.raises(ValueError, match="must have measurement noise where"):
        setup(config=noisy, **kw)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "wide"])
def test_a_bad_train_scale_is_refused_before_work(bad):
    with pytest.raises(ValueError, match="train_scale must be a finite number > 0"):
        setup(train=2, validate=2, test=2, stress=2, train_scale=bad)


def test_horizon_check_windows_are_the_metrics_of_the_two_loops(tmp_path):
    """``horizon_check``'s ``before`` and ``after`` (both windows of one recorded run of the
    evaluation loop) are the in-scan metrics' tracking MSE of the training loop over
    ``[settle, T_train]`` and of the evaluation loop over ``[T_train, T_validate]``,
    computed directly; the failed realizations are those ``failures`` names."""
    import json

    from tuning.problem import TuningProblem
    from tuning.run import horizon_check
    from vntsmc_jax import failures

    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.04, "validate_horizon": 0.08,
                               "weights": {"settle_time": 0.01}}))
    job = setup(config=cfg, train=2, validate=2, test=3, stress=2, seed=1)
    gains = job["g0"]._replace(varsigma=job["g0"].varsigma * 20)
    h = horizon_check(job, gains)
    pb, test = job["problem"], job["splits"].test
    m = pb.metrics(gains, test, "train")  # the training loop, [0.01, 0.04]
    late = TuningProblem(job["scenario"], job["par"], pb.train, pb.validate,
                         weights=pb.weights._replace(settle_time=0.04), train_horizon=0.04,
                         validate_horizon=0.08, measurement_noise=pb.measurement_noise)
    m_after = late.metrics(gains, test, "validate")  # the evaluation loop, [0.04, 0.08]
    ok = ~np.asarray(failures(pb.metrics(gains, test), pb.weights.lost_error).failed)
    assert h["used"] == int(ok.sum()) >= 1
    np.testing.assert_allclose(h["before"], np.asarray(m.mse_settled)[ok].mean(0), rtol=1e-9)
    np.testing.assert_allclose(h["after"], np.asarray(m_after.mse_settled)[ok].mean(0),
                               rtol=1e-9)
    assert h["ratio"] == pytest.approx(np.asarray(h["after"]) / np.asarray(h["before"]))
