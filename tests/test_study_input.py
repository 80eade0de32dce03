"""`vntsmc study` refuses bad numbers and studies that cannot fit, before anything runs;
the size it estimates is the size it writes."""

import jax
import numpy as np
import pytest

import vntsmc_jax as vj
from vntsmc_cli import main
from vntsmc_cli.jobs import study
from vntsmc_cli.jobs.study_store import StudyStore, npz_bytes

TINY = ["--controller", "NTSMC2", "--horizon", "0.05", "--settle-time", "0.01", "--chunk", "4"]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-1"])
def test_horizon_must_be_a_finite_positive_number(tmp_path, capsys, value):
    out = tmp_path / "out"
    assert main(["study", f"--horizon={value}", "--out", str(out)]) == 2
    assert "--horizon must be a finite number > 0" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("option, value, message", [
    ("--settle-time", "nan", "--settle-time must be a finite number >= 0"),
    ("--settle-time", "-0.1", "--settle-time must be a finite number >= 0"),
    ("--tolerance", "inf", "--tolerance must be a finite number > 0"),
    ("--horizon", "1e-6", "--horizon must be at least one sampling period"),
])
def test_other_numbers_are_checked_too(tmp_path, capsys, option, value, message):
    out = tmp_path / "out"
    assert main(["study", f"{option}={value}", "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_study_too_large_for_the_disk_and_memory_is_refused_with_figures(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "--realizations", "100000000000", *TINY, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--realizations 100000000000 is too many for this machine" in err
    assert " TB on disk" in err and "free" in err  # the estimate and what there is
    assert "of memory for the final join" in err and "available" in err
    assert not out.exists()  # nothing written: a later run needs no --resume


def test_memory_alone_can_refuse(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(study, "available_memory", lambda: 1000)
    assert main(["study", "--realizations", "64", *TINY, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "of memory for the final join" in err and "1 kB is available" in err
    assert "on disk" not in err
    assert not StudyStore(tmp_path).exists()


def test_disk_alone_can_refuse(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(study, "free_disk", lambda path: 1000)
    assert main(["study", "--realizations", "64", *TINY, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "on disk" in err and f"{tmp_path} has 1 kB free" in err
    assert "memory" not in err
    assert not StudyStore(tmp_path).exists()


def test_npz_bytes_is_what_the_store_writes(tmp_path):
    spec = {"a": ((None, 2), "float64"), "b": ((None,), "bool"), "t": ((7,), "float64")}
    store = StudyStore(tmp_path)
    store.open({"seed": 0}, resume=False)
    for rows in (1, 3, 256, 1001):
        store.save(f"c00_chunk{rows:07d}", {k: np.zeros(tuple(rows if d is None else d
                                                               for d in shape), dt)
                                            for k, (shape, dt) in spec.items()})
        size = (store.dir / f"c00_chunk{rows:07d}.npz").stat().st_size
        assert size == npz_bytes(spec, rows), rows


def test_bands_shapes_are_those_the_study_records():
    """The bands' shapes, derived without tracing the loop, are those it records."""
    sc = vj.get_scenario("arm")
    g = sc.gains["NTSMC2"]
    loop = vj.study_loop(sc, g, horizon=0.05, record_every=10)
    unc = vj.default_uncertainty(sc)
    real1 = jax.eval_shape(lambda k: vj.sample_realizations(unc, k, 1, sc), jax.random.key(0))
    traced = jax.eval_shape(lambda g, r: study._bands_of(loop, g, r), g, real1)
    assert study._bands_spec(loop, 2) == study._specs(traced)


@pytest.mark.slow
def test_estimate_matches_the_files_of_a_small_study(tmp_path):
    """Compiles and runs a study (two loops, ~1 min on 2 cores): slow."""
    sc = vj.get_scenario("arm")
    unc = vj.default_uncertainty(sc)
    controllers = {"NTSMC2": sc.gains["NTSMC2"], "AVNTSMC": sc.gains["AVNTSMC"]}
    cfg = vj.MetricsConfig(0.01)
    kw = dict(num=6, seed=0, horizon=0.02, config=cfg, chunk=4, band_subset=2, band_every=10)
    res = study.run_study(sc, controllers, unc, **kw, progress=None, checkpoint=tmp_path)
    parts = sum(p.stat().st_size for p in StudyStore(tmp_path).dir.glob("c*.npz"))
    study.save_study(res, tmp_path)
    loops = {}
    for name, g in controllers.items():
        loop = vj.study_loop(sc, g, horizon=kw["horizon"])
        loops[name] = (loop, vj.study_loop(sc, g, horizon=kw["horizon"], record_every=10))
    size = study.study_size(sc, loops, controllers, unc, num=6, config=cfg, chunk=4,
                                band_subset=2)
    assert size.checkpoint == parts
    assert size.metrics_npz == (tmp_path / "metrics.npz").stat().st_size
    rows = sum(v[0].nbytes for m in res.metrics.values() for v in m.values())
    assert size.row_bytes == rows
