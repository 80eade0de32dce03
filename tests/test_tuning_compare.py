"""`vntsmc tune-compare`: compare.json's documented keys and the `auto` portfolio row."""

import json
import math

import numpy as np

from tuning.compare import portfolio_row, rewrite_report, run_compare
from tuning.run import AUTO_METHODS, AUTO_SCHEDULE_METHODS, resolve_methods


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


def test_compare_writes_the_documented_keys(tmp_path):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    s = run_compare(methods=("random", "auto", "random+cmaes"), seeds=1, budget_seconds=0.6, train=4,
                    validate=4, test=4, stress=4, config=str(cfg), out=tmp_path / "cmp",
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
    assert (tmp_path / "cmp" / "compare.md").read_text().count("| auto |") == 2
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 0
    r = on_disk["methods"]["random"]
    assert r["perturbation_sigma"] == 0.05 and r["worst_perturbation_ratio"] >= 0
    # --report recomputes the summaries from the runs: the same numbers
    (tmp_path / "cmp" / "compare.md").unlink()
    again = rewrite_report(tmp_path / "cmp")
    assert again["methods"]["random"]["median_test_objective"] == r["median_test_objective"]
    assert (tmp_path / "cmp" / "compare.md").read_text().count("| auto |") == 2


def test_auto_depends_on_the_problem():
    assert resolve_methods("auto") == AUTO_METHODS
    assert resolve_methods("auto", scheduled=True) == AUTO_SCHEDULE_METHODS
