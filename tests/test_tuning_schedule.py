"""Tuning gain schedules: θ ↔ ScheduledGains, the zero-weight start, a tiny job, the CLI flags."""

import json

import numpy as np
import pytest

import vntsmc_cli
from tuning.parameterization import SCHEDULE_KEY, parameterize, to_gains, to_raw
from vntsmc_cli import build_parser
from vntsmc_cli.jobs.schedule_report import plot_schedules, schedule_curves
from vntsmc_cli.jobs.tune import run_tuning
from vntsmc_cli.tune import schedule_option
from vntsmc_jax import ScheduledGains, get_scenario, load_gains


def test_zero_weights_roll_out_as_the_constant_gains():
    sc = get_scenario("arm")
    g0 = sc.gains["AVNTSMC"]
    const = parameterize(g0)
    par = parameterize(g0, schedule={"knots": 3, "variable": "error"})
    flat = to_gains(const, to_raw(const))
    sg = to_gains(par, to_raw(par))
    assert isinstance(sg, ScheduledGains) and par.schedule.knots == (0.0, 0.5, 1.0)
    a = sc.closed_loop(flat, horizon=0.02)(*sc.arguments(flat))
    b = sc.closed_loop(sg, horizon=0.02)(*sc.arguments(sg))
    np.testing.assert_array_equal(np.asarray(a.e), np.asarray(b.e))
    np.testing.assert_array_equal(np.asarray(a.u), np.asarray(b.u))
    raw = to_raw(par)  # a nonzero schedule changes the rollout
    raw[SCHEDULE_KEY] = {k: w + 0.5 for k, w in raw[SCHEDULE_KEY].items()}
    c = sc.closed_loop(sg, horizon=0.02)(*sc.arguments(to_gains(par, raw)))
    assert not np.array_equal(np.asarray(a.u), np.asarray(c.u))


def test_schedule_figure(tmp_path):
    g0 = get_scenario("arm").gains["AVNTSMC"]
    par = parameterize(g0, free=["lam"], schedule={"knots": 2, "fields": ["lam", "d1"]},
                       horizon=0.5)
    raw = to_raw(par)
    raw[SCHEDULE_KEY]["lam"] = raw[SCHEDULE_KEY]["lam"].at[0].set(np.log(2.0))
    sg = to_gains(par, raw)
    lam = schedule_curves(sg, [0.0, 0.25, 0.5, 1.0])["lam"]
    np.testing.assert_allclose(lam[:, 0], [2.0, np.sqrt(2.0), 1.0, 1.0], rtol=1e-12)
    fig = plot_schedules(sg, references={"start": g0}, horizon=1.0, path=tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 0
    assert [a.get_title() for a in fig.axes if a.get_visible()] == ["λ", "d1"]


# A whole scheduled tuning job (~35-70 s on 2 cores): slow.
@pytest.mark.slow
def test_tiny_scheduled_tuning_job_writes_a_scheduled_gains_file(tmp_path):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    schedule = {"knots": 3, "variable": "time", "fields": ("lam", "d1")}
    s = run_tuning(config=cfg, train=2, validate=2, test=2, stress=2, method="random",
                   budget_seconds=3.0, out=tmp_path / "run", progress=False, figures=False,
                   schedule=schedule, final_attack_evals=0)
    assert s["config"]["schedule"] == {"variable": "time", "knots": [0.0, 0.0125, 0.025],
                                       "fields": ["d1", "lam"]}
    row = s["methods"]["random"]
    assert np.isfinite(row["validation"]) and row["evaluations"] > 0
    d = json.loads((tmp_path / "run" / "tuned_gains.json").read_text())
    assert set(d["schedule"]["weights"]) == {"d1", "lam"}
    g = load_gains(tmp_path / "run" / "tuned_gains.json", n=2)
    assert isinstance(g, ScheduledGains) and g.schedule.knots == (0.0, 0.0125, 0.025)
    assert np.shape(g.weights["lam"]) == (3, 2)
    wide = json.loads((tmp_path / "run" / "widened_raw.json").read_text())
    assert set(wide[SCHEDULE_KEY]) == {"d1", "lam"}  # the widened start: zero weights
    assert not np.any(np.asarray(wide[SCHEDULE_KEY]["lam"]))
    assert "AVNTSMC (preset)" in s["presets"]  # constant presets scored beside the schedule


def _parse(*argv):
    return build_parser().parse_args(list(argv))


@pytest.mark.parametrize("command", ["tune", "tune-compare"])
def test_schedule_flags(command):
    args = _parse(command, "--schedule", "3")
    assert schedule_option(args) == {"knots": 3, "variable": "time", "fields": None}
    args = _parse(command, "--schedule", "16", "--schedule-on", "error",
                  "--schedule-gains", "lam, varsigma")
    assert schedule_option(args) == {"knots": 16, "variable": "error",
                                     "fields": ("lam", "varsigma")}
    assert schedule_option(_parse(command)) is None
    with pytest.raises(ValueError, match="need --schedule"):
        schedule_option(_parse(command, "--schedule-gains", "lam"))
    with pytest.raises(SystemExit):
        _parse(command, "--schedule", "0")


def test_cli_refuses_schedule_options_without_schedule(capsys):
    assert vntsmc_cli.main(["tune", "--schedule-on", "error"]) == 2
    assert "need --schedule K" in capsys.readouterr().err
