"""``benchmarks/dimension_sweep.py``: one comparison per knot count, tabulated and drawn."""

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("dimension_sweep",
                                                  ROOT / "benchmarks" / "dimension_sweep.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class FakeCompare:
    """Stands in for ``run_compare``: records its arguments, answers a summary whose numbers
    depend on the knot count and the method (``cmaes`` the gradient-free reference)."""

    def __init__(self):
        self.calls = []

    def value(self, m, k):
        return 1.0 / k + (0.5 if m == "cmaes" else 0.25)

    def __call__(self, **kw):
        self.calls.append(kw)
        k = kw["schedule"]["knots"]
        methods = {}
        for m in kw["methods"]:
            v = self.value(m, k)
            methods[m] = {"uses_gradient": m != "cmaes", "median_test_objective": v,
                          "median_test_ci95": [0.9 * v, 1.2 * v], "test_failed_total": k % 3,
                          "test_diverged_total": 0,
                          "vs_reference": None if m == "cmaes" else {
                              "seeds": 2, "wins": 2, "ties": 0, "losses": 0,
                              "median_difference": -0.25, "difference_ci95": [-0.3, -0.2],
                              "verdict": "better"}}
        return {"config": {"params": 10 + 10 * k}, "methods": methods,
                "reference": {"method": "cmaes"}}


def test_sweep_runs_one_comparison_per_knot_count(tmp_path):
    mod, fake = _module(), FakeCompare()
    assert mod.main(["--knots", "2,4", "--methods", "cmaes,guided", "--seeds", "2",
                     "--budget-evals", "40", "--train", "3", "--out", str(tmp_path / "sw"),
                     "--quiet"], compare=fake) == 0
    assert [c["schedule"]["knots"] for c in fake.calls] == [2, 4]
    for c in fake.calls:
        assert (c["budget_evals"], c["seeds"], c["train"], c["methods"]) == (
            40.0, 2, 3, ("cmaes", "guided"))
        assert c["schedule"]["variable"] == "time" and c["diagnostics"] is False
        assert Path(c["out"]).name == f"knots{c['schedule']['knots']}"
    s = json.loads((tmp_path / "sw" / "dimension_sweep.json").read_text())
    assert s["params"] == {"2": 30, "4": 50} and s["knots"] == [2, 4]
    for m in ("cmaes", "guided"):
        rows = s["methods"][m]
        assert [r["params"] for r in rows] == [30, 50]
        for r in rows:
            v = fake.value(m, r["knots"])
            assert math.isclose(r["median_test_objective"], v)
            assert r["median_test_ci95"] == pytest.approx([0.9 * v, 1.2 * v])
    assert s["methods"]["cmaes"][0]["vs_reference"] is None
    assert s["methods"]["guided"][1]["vs_reference"]["verdict"] == "better"
    md = (tmp_path / "sw" / "dimension_sweep.md").read_text()
    assert "| cmaes | 2 | 30 |" in md and "(reference)" in md and "2 / 0 / 0 vs cmaes" in md
    png = (tmp_path / "sw" / "dimension_sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_report_re_renders_the_stored_sweep(tmp_path, capsys):
    """``--report DIR`` rebuilds the table and the figure from ``dimension_sweep.json``
    alone (no comparison runs), and names a missing file."""
    mod, fake = _module(), FakeCompare()
    out = tmp_path / "sw"
    mod.main(["--knots", "2,4", "--methods", "cmaes,guided", "--seeds", "2",
              "--budget-evals", "40", "--out", str(out), "--quiet"], compare=fake)
    first = (out / "dimension_sweep.md").read_text()
    (out / "dimension_sweep.md").unlink()
    (out / "dimension_sweep.png").unlink()
    assert mod.main(["--report", str(out)], compare=None) == 0
    assert (out / "dimension_sweep.md").read_text() == first
    assert (out / "dimension_sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(fake.calls) == 2  # only the first run's two comparisons
    with pytest.raises(SystemExit):
        mod.main(["--report", str(tmp_path / "nothing")])
    assert "no " in capsys.readouterr().err


def test_bad_arguments_are_refused(tmp_path):
    mod = _module()
    with pytest.raises(ValueError, match="--knots"):
        mod.sweep([0, 4], ["cmaes"], seeds=1, budget_evals=10, out=tmp_path,
                  compare=FakeCompare())
    with pytest.raises(SystemExit):
        mod.main(["--knots", "a,b", "--out", str(tmp_path)], compare=FakeCompare())
    with pytest.raises(SystemExit):
        mod.main(["--seeds", "0", "--out", str(tmp_path)], compare=FakeCompare())


@pytest.mark.slow  # minutes of compilation on 2 cores
def test_sweep_with_the_real_comparison(tmp_path):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}, "continuation": False}))
    s = _module().sweep([1, 2], ["random"], seeds=1, budget_evals=8, out=tmp_path / "sw",
                        progress=False, train=2, validate=2, test=2, stress=2, config=str(cfg))
    # the arm's 10 constant gains plus 5 gains x 2 joints per knot
    assert s["params"] == {"1": 20, "2": 30}
    assert all(math.isfinite(r["median_test_objective"]) for r in s["methods"]["random"])
