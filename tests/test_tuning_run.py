"""The whole tuning job on a tiny configuration: both baselines, their starts, the report.

The end-to-end run compiles a dozen loops (~1-3 min on 2 cores): marked slow.
"""

import json

import pytest

from tuning.parameterization import parameterize, to_gains, to_raw
from tuning.run import default_horizons, run_tuning
from vntsmc_jax import get_scenario, load_gains


def test_default_horizons_follow_the_scenario():
    assert default_horizons(get_scenario("arm")) == (2.0, 4.0, 0.5)
    sc = get_scenario("spacecraft")
    T = float(sc.horizon)
    assert default_horizons(sc) == (T / 2, T / 2, T / 10)
    cfg = {"train_horizon": 1.0, "weights": {"settle_time": 0.25}}
    assert default_horizons(sc, cfg) == (1.0, T / 2, 0.25)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    cfg = out / "cfg.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    s = run_tuning(config=cfg, train=2, validate=2, steps=2, budget_seconds=60.0,
                   out=out / "run", progress=False)
    return out / "run", s


@pytest.mark.slow
def test_fair_baseline_starts_from_the_widened_gains(tiny_run):
    out, s = tiny_run
    c = s["comparison"]
    names = [r["name"] for r in s["rows"]]
    assert any(n.startswith("fair baseline") for n in names)
    assert any(n.startswith("paper-start baseline") for n in names)
    assert any(n.startswith("widened") for n in names)
    # Random search only accepts improvements: the fair baseline's first point is the
    # widened start, so its best training objective is the widening's best score or lower.
    hist = json.loads((out / "history.json").read_text())
    widened = min(p["train_objective"] for p in hist["continuation"])
    assert hist["fair_baseline"]["train"][0] == pytest.approx(widened, rel=1e-9)
    assert min(hist["fair_baseline"]["train"]) <= widened
    paper = hist["continuation"][0]["train_objective"]  # ς x1: the paper's gains
    assert hist["baseline"]["train"][0] == pytest.approx(paper, rel=1e-9)
    # Equal time: the fair baseline gets Adam's wall time, which excludes the widening.
    assert c["fair_baseline_wall"] >= c["adam_wall"]
    assert c["adam_wall"] + c["widening_wall"] == pytest.approx(c["gradient_wall"], rel=1e-9)
    assert c["adam_beats_fair_baseline"] == (c["gradient_validation"]
                                             < c["fair_baseline_validation"])
    rep = (out / "report.md").read_text()
    assert "Fair baseline" in rep and "Paper-start baseline" in rep
    g = load_gains(out / "fair_baseline_gains.json", n=2)
    assert float(min(g.varsigma)) > 0


@pytest.mark.slow
def test_widened_start_is_saved_for_resume(tiny_run):
    out, _ = tiny_run
    sc = get_scenario("arm")
    par = parameterize(sc.gains["AVNTSMC"])
    from tuning.parameterization import raw_from_json

    raw = raw_from_json(par, json.loads((out / "widened_raw.json").read_text()))
    g = to_gains(par, raw)
    # Only ς moves in the widening, by a power of its factor 3.
    ratio = float(g.varsigma[0] / sc.gains["AVNTSMC"].varsigma[0])
    assert any(abs(ratio - 3.0**k) < 1e-9 * 3.0**k for k in range(7)), ratio
    for k in ("lam", "d1", "d2", "d3"):
        assert to_raw(par)[k].tolist() == raw[k].tolist()
