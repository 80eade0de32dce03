"""`vntsmc verify`: exit status 1 with a failing plant, 0 without, its files; and every bad
input refused with status 2 before any work (nothing written)."""

import json

import pytest

import vntsmc_jax as vj
from vntsmc_cli import main

SC = vj.get_scenario("arm")
# 1 s of the arm, a quarter of its default box: the paper's NTSMC3 fails on most of these
# plants.
TINY = ["--horizon", "1.0", "--settle-time", "0.5", "--scale", "0.25"]


@pytest.fixture(scope="module")
def gains_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("gains")
    paths = {}
    for name in ("NTSMC2", "NTSMC3"):
        paths[name] = d / f"{name}.json"
        vj.save_gains(SC.gains[name], paths[name])
    paths["spacecraft"] = d / "spacecraft.json"
    sp = vj.get_scenario("spacecraft")
    vj.save_gains(sp.gains[sp.default_controller], paths["spacecraft"])
    return paths


@pytest.mark.slow  # compiles the forward, gradient and recording programs of a job
def test_a_failing_plant_is_exit_1_with_its_files(tmp_path, gains_files, capsys):
    out = tmp_path / "v"
    rc = main(["verify", "--gains", str(gains_files["NTSMC3"]), *TINY, "--budget-evals", "48",
               "--out", str(out)])
    assert rc == 1
    d = json.loads((out / "verify.json").read_text())
    assert d["failed"] and d["worst"]["failed"] and d["worst"]["badness"] > 0
    assert set(d["methods"]) == {"gradient", "random", "cmaes"}
    for r in d["methods"].values():
        assert r["evals"] <= 48 and len(r["curve_evals"]) == len(r["curve_best"]) >= 1
    w = d["worst"]
    assert len(w["z"]) == d["dim"] == len(d["names"]) == len(d["sensitivity"])
    assert set(w["physical"]) >= {"true_params", "x0", "disturbance", "payload_kg"}
    assert w["named"]["payload"].endswith("kg")
    assert d["compile_seconds"] > 0 and d["grad_cost_measured"]["ratio"] > 0
    tm = d["timings"]
    assert tm["compile"] == d["compile_seconds"] and tm["figures"] > 0
    assert tm["job"] >= sum(v for k, v in tm.items() if k != "job")
    for f in ("report.md", "verify_trajectory.png", "verify_curves.png",
              "verify_sensitivity.png"):
        assert (out / f).stat().st_size > 0
    assert "A failing plant was found" in (out / "report.md").read_text()
    # a finished run is not replaced without --overwrite
    capsys.readouterr()
    assert main(["verify", "--gains", str(gains_files["NTSMC3"]), *TINY,
                 "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


@pytest.mark.slow
def test_no_failing_plant_is_exit_0(tmp_path, gains_files):
    out = tmp_path / "v"
    # the paper's NTSMC gains lose tracking on some plants of even a quarter of the box
    # (NTSMC1 on one of 16 random ones); a fiftieth of it stays close to the nominal plant
    rc = main(["verify", "--gains", str(gains_files["NTSMC2"]), *TINY[:4], "--scale", "0.02",
               "--budget-evals", "16", "--methods", "random", "--no-figures",
               "--out", str(out)])
    d = json.loads((out / "verify.json").read_text())
    assert rc == 0, d["worst"]
    assert not d["failed"] and d["worst"]["badness"] < 0 and list(d["methods"]) == ["random"]


@pytest.mark.parametrize("args, message", [
    (["--scale", "0"], "--scale must be a finite number > 0"),
    (["--scale", "-1"], "--scale must be a finite number > 0"),
    (["--scale", "nan"], "--scale must be a finite number > 0"),
    (["--budget-evals", "nan"], "--budget-evals must be a whole number"),
    (["--budget-evals", "-5"], "--budget-evals must be a whole number"),
    (["--budget-evals", "2.5"], "--budget-evals must be a whole number"),
    (["--methods", "gradient,annealing"], "unknown method 'annealing'"),
    (["--fix", "payload=3"], "z must lie in [-1, 1]"),
    (["--fix", "mass=1"], "unknown uncertainty coordinate 'mass'"),
    (["--horizon", "0"], "--horizon must be a finite number > 0"),
])
def test_bad_input_is_refused_before_any_work(tmp_path, gains_files, capsys, args, message):
    out = tmp_path / "v"
    rc = main(["verify", "--gains", str(gains_files["NTSMC2"]), *args, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "vntsmc verify: error:" in err and message in err
    assert not out.exists()


def test_gains_of_another_plant_or_no_file_are_refused(tmp_path, gains_files, capsys):
    out = tmp_path / "v"
    assert main(["verify", "--gains", str(gains_files["spacecraft"]), "--out", str(out)]) == 2
    assert "degrees of freedom" in capsys.readouterr().err
    assert main(["verify", "--gains", str(tmp_path / "none.json"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["verify", "--gains", str(gains_files["NTSMC2"]), "--plant", "boat",
                 "--out", str(out)]) == 2
    assert not out.exists()
