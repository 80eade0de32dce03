"""`vntsmc tune-compare`: compare.json's documented keys and the `auto` portfolio row."""

import json
import math

import numpy as np
import pytest

from tuning.compare import (
    bootstrap_median_ci,
    decide,
    estimator_of,
    gradient_diagnostics,
    paired_statistics,
    portfolio_row,
    verdict,
)
from tuning.run import AUTO_METHODS, AUTO_SCHEDULE_METHODS, resolve_methods
from vntsmc_cli.jobs.compare import rewrite_report, run_compare


def _row(validation, evaluations, seconds):
    return {"method": "x", "validation": validation, "test_objective": validation + 1.0,
            "evaluations": evaluations, "queries": 1, "gradient_evaluations": 0,
            "compile_seconds": 1.0, "search_seconds": seconds, "validation_seconds": 0.1,
            "wall_seconds": seconds + 1.0}


class _Res:
    def __init__(self, seconds, best):
        self.history = {"event": ["validate"] * len(seconds), "seconds": seconds,
                        "wall": seconds, "best_validation": best}


def test_portfolio_row_keeps_the_lowest_validation_member_and_sums_costs():
    rows = {"random": _row(5.0, 10, 2.0), "cmaes": _row(3.0, 30, 2.5)}
    res = {"random": _Res([0.5, 1.5], [7.0, 5.0]), "cmaes": _Res([1.0, 2.0], [6.0, 3.0])}
    row, hist = portfolio_row(rows, res)
    assert row["chosen"] == "cmaes" and row["method"] == "auto"
    assert row["test_objective"] == 4.0 and row["validation"] == 3.0
    assert row["evaluations"] == 40 and math.isclose(row["search_seconds"], 4.5)
    # members end to end: cmaes's clock starts where random's search ended (2.0 s)
    assert hist["seconds"] == [0.5, 1.5, 3.0, 4.0]
    assert hist["best_validation"] == [7.0, 5.0, 5.0, 3.0]  # best so far, never rising
    nan_rows = {"random": _row(math.nan, 1, 1.0), "cmaes": _row(9.0, 1, 1.0)}
    assert portfolio_row(nan_rows, res)[0]["chosen"] == "cmaes"  # NaN is never chosen


@pytest.mark.slow  # the default run's time on a fresh machine: an evaluation-budget compare
# runs below
def test_compare_writes_the_documented_keys(tmp_path):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    s = run_compare(methods=("random", "auto", "random+cmaes"), seeds=1, budget_seconds=0.6,
                    train=4, validate=4, test=4, stress=4, config=str(cfg), out=tmp_path / "cmp",
                    diagnostics=False, progress=False)
    on_disk = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert on_disk["methods"].keys() == {"random", "auto", "random+cmaes"}
    both = on_disk["methods"]["random+cmaes"]["runs"][0]
    assert both["members"] == ["random", "cmaes"] and both["chosen"] in both["members"]
    for name, m in on_disk["methods"].items():
        assert isinstance(m["uses_gradient"], bool)
        assert np.isfinite(m["median_test_objective"])
        (run,) = m["runs"]
        for key in ("seed", "test_objective", "test_diverged", "stress_diverged",
                    "evaluations", "compile_seconds", "search_seconds"):
            assert key in run, (name, key)
    assert on_disk["methods"]["auto"]["runs"][0]["chosen"] in AUTO_METHODS
    assert s["config"]["methods"] == ["random", "auto", "random+cmaes"]
    assert s["config"]["auto"] == list(AUTO_METHODS)
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert md.count("| auto |") == 3  # the summary, the decision and the per-seed tables
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 0
    ref = on_disk["reference"]["method"]
    free = {m: r["median_test_objective"] for m, r in on_disk["methods"].items()
            if not r["uses_gradient"]}
    assert ref in free  # a gradient-free entry, the one with the lowest median test
    assert free[ref] == min(free.values())
    assert on_disk["methods"][ref]["vs_reference"] is None
    for name, m in on_disk["methods"].items():
        lo, hi = m["median_test_ci95"]
        assert lo == hi == m["median_test_objective"]  # one seed
        if name != ref:
            assert m["vs_reference"]["seeds"] == 1
        for key in ("test_failed_total", "stress_failed_total"):
            assert m[key] is None or m[key] >= m[key.replace("failed", "diverged")]
    r = on_disk["methods"]["random"]
    assert r["perturbation_sigma"] == 0.05 and r["worst_perturbation_ratio"] >= 0
    # --report recomputes the summaries from the runs: the same numbers
    (tmp_path / "cmp" / "compare.md").unlink()
    again = rewrite_report(tmp_path / "cmp")
    assert again["methods"]["random"]["median_test_objective"] == r["median_test_objective"]
    assert again["reference"] == on_disk["reference"]
    assert (tmp_path / "cmp" / "compare.md").read_text() == md


def test_auto_depends_on_the_problem():
    assert resolve_methods("auto") == AUTO_METHODS
    assert resolve_methods("auto", scheduled=True) == AUTO_SCHEDULE_METHODS


# -- the statistics that decide --------------------------------------------------------------

def _exact_median_quantile(q, x):
    """The ``q`` quantile of the bootstrap median of 5 distinct values, by hand: the median
    of a resample is ``<= x_(j)`` when at least 3 of its 5 draws are, so
    ``P(median <= x_(j)) = P(Binomial(5, j/5) >= 3)``; the quantile is the first ``x_(j)``
    whose probability exceeds ``q`` (none of the levels below falls on a jump)."""
    x = np.sort(x)
    for j in range(1, 6):
        p = j / 5
        cdf = sum(math.comb(5, k) * p**k * (1 - p) ** (5 - k) for k in range(3, 6))
        if cdf > q:
            return x[j - 1]
    raise AssertionError


@pytest.mark.parametrize("level", [0.95, 0.8, 0.5])
def test_bootstrap_median_ci_against_the_exact_bootstrap(level):
    x = [4.0, 1.0, 16.0, 2.0, 8.0]
    ci = bootstrap_median_ci(x, level=level)
    assert ci == [_exact_median_quantile((1 - level) / 2, x),
                  _exact_median_quantile((1 + level) / 2, x)]
    # the levels give [1, 16] (P(median = min) = 0.058 > 0.025), [2, 8] and [2, 8]
    assert bootstrap_median_ci(x) == [1.0, 16.0]
    assert bootstrap_median_ci(x, level=0.8) == [2.0, 8.0]


def test_bootstrap_median_ci_edge_cases_and_determinism():
    assert bootstrap_median_ci([3.5]) == [3.5, 3.5]
    assert bootstrap_median_ci([]) is None
    assert bootstrap_median_ci([math.nan, None, math.inf]) is None
    assert bootstrap_median_ci([2.0, None, math.nan, 2.0]) == [2.0, 2.0]
    # two values: each extreme has probability 1/4 > 2.5 %, the midpoint 1/2
    assert bootstrap_median_ci([1.0, 3.0]) == [1.0, 3.0]
    assert bootstrap_median_ci([1.0, 3.0], level=0.4) == [2.0, 2.0]
    rng = np.random.default_rng(5)
    for n in (2, 3, 4, 7, 12, 31):
        for draw in (rng.standard_normal(n), rng.lognormal(0, 2, n), rng.integers(0, 3, n)):
            lo, hi = bootstrap_median_ci(draw)
            assert lo <= np.median(draw) <= hi, (n, draw)
            assert bootstrap_median_ci(draw) == [lo, hi]  # seeded: the same every time
            assert np.min(draw) <= lo and hi <= np.max(draw)
    with pytest.raises(ValueError):
        bootstrap_median_ci([1.0], level=1.0)


def _runs(values, seeds=None):
    seeds = range(len(values)) if seeds is None else seeds
    return [{"seed": s, "test_objective": v} for s, v in zip(seeds, values, strict=True)]


def test_paired_statistics_by_hand():
    """Seeds 0-3 paired (seed 4 only in the reference): wins 0.5 < 1 and 2 < 3, losses
    2.5 > 2 and inf > 1; differences over the finite pairs -0.5, 0.5, -1: median -0.5, and
    each extreme of three has bootstrap probability 7/27 > 2.5 %: the interval [-1, 0.5]."""
    vs = paired_statistics(_runs([0.5, 2.5, 2.0, math.inf]), _runs([1.0, 2.0, 3.0, 1.0, 0.0]))
    assert {k: vs[k] for k in ("seeds", "wins", "ties", "losses")} == {
        "seeds": 4, "wins": 2, "ties": 0, "losses": 2}
    assert vs["median_difference"] == -0.5
    assert vs["difference_ci95"] == [-1.0, 0.5]
    assert verdict(vs) == "undecided"
    same = paired_statistics(_runs([1.0, 2.0]), _runs([1.0, 2.0]))
    assert (same["ties"], same["median_difference"], same["difference_ci95"]) == (2, 0.0, [0, 0])
    none = paired_statistics(_runs([math.nan]), _runs([1.0]))
    assert (none["losses"], none["median_difference"], none["difference_ci95"]) == (1, None, None)
    assert verdict(none) == "-"


def _summary(values, gradient):
    return {"uses_gradient": gradient, "median_test_objective": float(np.median(values)),
            "runs": _runs(values)}


def test_decide_pairs_every_entry_with_the_best_gradient_free_one():
    base = np.array([3.0, 1.0, 4.0, 1.5, 5.0])
    methods = {"random": _summary(base + 1.0, False), "cmaes": _summary(base, False),
               "gradient": _summary(base - 0.25 * np.arange(1, 6), True),
               "alpha": _summary(base + np.array([1, -1, 1, -1, 1]), True)}
    ref = decide(methods)
    assert ref["method"] == "cmaes" and methods["cmaes"]["vs_reference"] is None
    g = methods["gradient"]["vs_reference"]
    assert (g["wins"], g["median_difference"], g["verdict"]) == (5, -0.75, "better")
    assert g["difference_ci95"][1] < 0
    r = methods["random"]["vs_reference"]
    assert (r["losses"], r["difference_ci95"], r["verdict"]) == (5, [1.0, 1.0], "worse")
    a = methods["alpha"]["vs_reference"]
    assert (a["wins"], a["losses"], a["verdict"]) == (2, 3, "undecided")
    only_gradient = {"gradient": _summary(base, True)}
    assert decide(only_gradient)["method"] is None
    assert only_gradient["gradient"]["vs_reference"] is None


def _stored_run(seed, test, diverged, **counts):
    return {"seed": seed, "test_objective": test, "stress_objective": test + 1.0,
            "validation": test, "test_diverged": diverged, "stress_diverged": diverged,
            "evaluations_per_second": 10.0, "compile_seconds": 1.0, **counts}


def test_report_renders_decisions_and_failed_counts(tmp_path):
    """``--report`` on a compare.json whose rows have no lost/failed counts (older) and on
    one whose rows have them: failed (diverged) cells, the decision table."""
    old = [_stored_run(s, t, 1) for s, t in enumerate([3.0, 2.0, 4.0])]
    new = [_stored_run(s, t, 1, test_lost=2, test_failed=3, stress_lost=0, stress_failed=1)
           for s, t in enumerate([2.0, 1.0, 3.5])]
    cfg = {"plant": "arm", "controller": "avntsmc", "methods": ["cmaes", "gradient"],
           "seeds": 3, "budget_seconds": 1.0, "train": 1, "validate": 1, "test": 1,
           "stress": 1, "stress_factor": 1.5, "auto": ["random"]}
    (tmp_path / "compare.json").write_text(json.dumps(
        {"config": cfg, "methods": {"cmaes": {"runs": old}, "gradient": {"runs": new}}}))
    s = rewrite_report(tmp_path)
    assert s["reference"]["method"] == "cmaes"
    assert s["methods"]["cmaes"]["test_failed_total"] is None
    assert s["methods"]["gradient"]["test_failed_total"] == 9
    assert s["methods"]["gradient"]["stress_lost_total"] == 0
    md = (tmp_path / "compare.md").read_text()
    assert "| - (3) | - (3) |" in md  # cmaes: failed unknown, 3 diverged
    assert "| 9 (3) | 3 (3) |" in md
    assert "| gradient | yes | 2 [1, 3.5] | 3 / 0 / 0 | -1 [-1, -0.5] | better |" in md
    assert "| cmaes | no | 3 [2, 4] | (reference) |" in md
    assert json.loads((tmp_path / "compare.json").read_text())["reference"] == s["reference"]


@pytest.mark.slow  # ~30 s of compilation on 2 cores
def test_compare_runs_every_method_on_time_and_error_schedules(tmp_path):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    s = run_compare(methods=("random",), seeds=1, budget_seconds=0.4, train=2, validate=2,
                    test=2, stress=2, config=str(cfg), out=tmp_path / "cmp", diagnostics=False,
                    progress=False,
                    schedule={"knots": 2, "variable": "time,error", "fields": ("lam",)})
    assert set(s["methods"]) == {"random@time", "random@error"}
    assert s["config"]["schedule_variables"] == ["time", "error"]
    for name, m in s["methods"].items():
        assert m["runs"][0]["method"] == name and np.isfinite(m["median_test_objective"])
    with pytest.raises(ValueError, match="--schedule-on"):
        run_compare(methods=("random",), seeds=1, budget_seconds=0.4, out=tmp_path / "bad",
                    progress=False, schedule={"knots": 2, "variable": "speed"})


def test_compare_on_an_evaluation_budget(tmp_path):
    """``budget_evals``: every method stops on its evaluation budget (within half a query),
    whatever the clock says, and compare.json/md say which budget ran."""
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}, "continuation": False}))
    s = run_compare(methods=("random",), seeds=1, budget_evals=20, budget_seconds=1e-9,
                    train=2, validate=2, test=2, stress=2, config=str(cfg),
                    out=tmp_path / "cmp", diagnostics=False, progress=False)
    c = json.loads((tmp_path / "cmp" / "compare.json").read_text())["config"]
    assert (c["budget"], c["budget_evals"], c["budget_seconds"]) == ("evals", 20.0, None)
    assert c["params"] == 10  # the arm's constant AVNTSMC gains
    (run,) = s["methods"]["random"]["runs"]
    # 8 candidates a query: the third (24 units) fits more than half, the fourth would not;
    # a 1e-9 s budget would have stopped before the first query
    assert run["stop"] == "budget" and run["units"] == 24.0 and run["queries"] == 3
    assert "20 evaluation units" in (tmp_path / "cmp" / "compare.md").read_text()
    with pytest.raises(ValueError, match="--budget-evals"):
        run_compare(methods=("random",), seeds=1, budget_evals=0, out=tmp_path / "bad",
                    progress=False)


def test_report_tabulates_each_estimator_cost_and_direction(tmp_path):
    """compare.md's estimator table: units and seconds per query from the runs, cosines
    from the stored diagnostics at the start and at each method's end point."""
    runs = [dict(_stored_run(s, t, 0), queries=10, evaluations=20.0, units=50.0 * (s + 1),
                 search_seconds=2.0 * (s + 1)) for s, t in enumerate([3.0, 2.0, 4.0])]
    cfg = {"plant": "arm", "controller": "avntsmc", "methods": ["random", "alpha"],
           "seeds": 3, "budget_seconds": 1.0, "train": 1, "validate": 1, "test": 1,
           "stress": 1, "stress_factor": 1.5, "auto": ["random"]}
    cos = {"pathwise": 0.1, "first_order": 0.2, "zeroth": 0.5, "alpha": 0.25, "ivw": 0.3}
    diag = {"seed": 0, "at_start": {"sigma": 0.3, "pairs": 8, "reference_pairs": 16,
                                    "reference_halves": 0.75,
                                    "pathwise_vs_zeroth": 0.0, "first_order_vs_zeroth": 0.0,
                                    "vs_reference": cos},
            "at_end": {"alpha": {"estimator": "alpha", "vs_reference": {**cos, "alpha": -0.4}}}}
    (tmp_path / "compare.json").write_text(json.dumps(
        {"config": cfg, "methods": {"random": {"runs": runs}, "alpha": {"runs": runs}},
         "diagnostics": diag}))
    md = rewrite_report(tmp_path) and (tmp_path / "compare.md").read_text()
    # per query: median over seeds of 5, 10, 15 units (not evaluations) and 0.2, 0.4, 0.6 s
    assert "| alpha | alpha | 10 | 0.4 | +0.250 | -0.400 |" in md
    assert "| (ceiling) | zeroth | - | - | +0.500 | - |" in md
    assert "| (reference's two halves) | zeroth | - | - | +0.750 | - |" in md
    assert "| random | " not in md.split("Gradient estimators")[1]  # gradient-free: no row


def test_every_gradient_method_names_an_estimator_the_diagnostics_report():
    """``Method.estimator``: each gradient-using method's estimator is one of the keys of
    ``gradient_diagnostics``'s cosines; a gradient-free method or a portfolio has none."""
    from tuning.methods import METHODS

    class Quadratic:  # the diagnostics need only losses and pathwise gradients
        dim = 3

        def losses(self, x):
            return np.sum(np.atleast_2d(x) ** 2, axis=1)

        def value_and_grad(self, x):
            x = np.atleast_2d(x)
            return np.sum(x ** 2, axis=1), 2 * x

    reported = gradient_diagnostics(Quadratic(), np.ones(3), reference_pairs=8)["vs_reference"]
    for name, factory in METHODS.items():
        m = factory()
        if m.uses_gradient:
            assert estimator_of(name) == m.estimator and m.estimator in reported, name
        else:
            assert estimator_of(name) is None, name
    assert estimator_of("smoothed") == "first_order" and estimator_of("hybrid") == "pathwise"
    assert estimator_of("auto") is None
