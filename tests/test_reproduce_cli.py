"""`vntsmc reproduce`: files, public npz format, report, CLI errors."""

import json

import numpy as np
import pytest

from vntsmc_cli import main
from vntsmc_jax import paper, save_gains, scheduled_gains

#: A scheduled NTSMC2 (λ eased in over 0.2 s): simulated on a loop of its own.
SCHEDULED = scheduled_gains(paper.GAINS["NTSMC2"], [0.0, 0.1, 0.2], ["lam"],
                            weights={"lam": [[-0.5, -0.5], [-0.2, -0.1], [0.0, 0.0]]})


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    gains = out / "mine.json"
    save_gains(paper.GAINS["AVNTSMC"]._replace(varsigma=paper.GAINS["AVNTSMC"].varsigma * 50),
               gains)
    save_gains(SCHEDULED, out / "sched.json")
    rc = main(["reproduce", "--out", str(out), "--horizon", "0.3", "--no-variants",
               "--gains", str(gains), "--gains", str(out / "sched.json")])
    assert rc == 0
    return out


def test_npz_public_format(reproduced):
    for name in paper.CONTROLLERS:
        with np.load(reproduced / f"{name}.npz") as z:
            N = 600
            assert z["t"].shape == (N,) and z["t"].dtype == np.float64
            for key in ("q", "qd", "e", "tau"):
                assert z[key].shape == (N, 2) and z[key].dtype == np.float64, key
            np.testing.assert_allclose(z["t"], np.arange(N) * paper.SAMPLING_PERIOD, rtol=0,
                                       atol=1e-15)
            np.testing.assert_allclose(z["e"], z["q"] - z["qd"], rtol=0, atol=1e-15)
            np.testing.assert_allclose(z["qd"][:, 0], np.sin(np.pi * z["t"]), atol=1e-14)
            assert np.max(np.abs(z["tau"])) <= paper.SATURATION
            np.testing.assert_array_equal(z["q"][0], [0.5, 0.5])
    assert (reproduced / "MINE.npz").exists()


def test_scheduled_gains_run_their_schedule(reproduced):
    """The scheduled file runs on its own loop: it equals a direct rollout of the schedule
    and differs from its constant base gains (NTSMC2) while the schedule is active."""
    traj = paper.closed_loop(SCHEDULED, horizon=0.3)(*paper.arguments(SCHEDULED))
    with np.load(reproduced / "SCHED.npz") as z, np.load(reproduced / "NTSMC2.npz") as base:
        np.testing.assert_allclose(z["e"], np.asarray(traj.e), rtol=0, atol=1e-12)
        assert np.max(np.abs(z["tau"][:200] - base["tau"][:200])) > 1.0
    rep = json.loads((reproduced / "report.json").read_text())
    assert rep["gains"]["SCHED"]["schedule"]["knots"] == [0.0, 0.1, 0.2]


def test_report_files(reproduced):
    rep = json.loads((reproduced / "report.json").read_text())
    keys = {c["key"] for c in rep["claims"]}
    assert keys == {"acceptable_after_1_5s", "ntsmc1_joint2_error", "ntsmc2_overshoot",
                    "ntsmc3_overshoot", "chattering", "avntsmc_peak_torque"}
    assert set(rep["metrics"]) == {*paper.CONTROLLERS, "MINE", "SCHED"}
    for m in rep["metrics"].values():
        assert len(m["peak_torque"]) == 2 and m["peak_torque"][0] <= 80.0
    md = (reproduced / "report.md").read_text()
    assert "| claim | paper | ours | holds |" in md
    assert "max \\|e\\|" in md  # pipes inside cells are escaped
    for i, name in enumerate(paper.CONTROLLERS, start=1):
        assert (reproduced / f"fig{i}_{name}.png").stat().st_size > 10_000


def test_metrics_against_hand_computation():
    from vntsmc_cli.jobs.reproduce import controller_metrics

    t = np.arange(4000) * 5e-4
    e = np.stack([0.5 * np.cos(2 * np.pi * t), 0.1 * np.ones_like(t)], axis=1)
    tau = np.stack([80 * np.sign(np.sin(2 * np.pi * t)), np.zeros_like(t)], axis=1)
    m = controller_metrics(t, e, tau)
    assert m["joint1_overshoot"] == pytest.approx(0.5)  # cos reaches -0.5 at t = 0.5 s
    assert m["max_error_after_1_5s"] == pytest.approx([0.5, 0.1])
    assert m["rms_error_after_1_5s"][1] == pytest.approx(0.1)
    assert m["peak_torque"] == [80.0, 0.0]
    # 0 -> +80 at the first sample, then a 160 N·m switch at t = 0.5, 1.0, 1.5 s; over 2 s.
    assert m["torque_tv_per_s"][0] == pytest.approx((80 + 3 * 160) / 2.0, rel=1e-12)


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert main(["reproduce", "--horizon", "-1", "--out", str(tmp_path)]) == 2
    assert "horizon" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"controller": "avntsmc"}')
    assert main(["reproduce", "--gains", str(bad), "--out", str(tmp_path)]) == 2
    assert "missing keys" in capsys.readouterr().err


def _fake_report():
    """A report with the reproduction's variants and distinct made-up metrics."""
    from vntsmc_cli.jobs.reproduce import VARIANTS
    from vntsmc_jax import gains_to_dict

    def metrics(i):
        return {name: {"max_error_after_1_5s": [0.01 * (i + 1), 0.001 * (j + 1)],
                       "torque_tv_per_s": [100.0 * (i + 1) + j, 1.0]}
                for j, name in enumerate(paper.CONTROLLERS)}

    variants = [{"variant": label, "options": options, "varsigma": vs, "metrics": metrics(i)}
                for i, (label, options, vs) in enumerate(VARIANTS[1:], start=1)]
    return {"metrics": metrics(0), "variants": variants,
            "gains": {k: gains_to_dict(g) for k, g in paper.GAINS.items()}}


def test_varsigma_sweep_separates_the_rate_variants():
    import matplotlib

    matplotlib.use("Agg")
    from vntsmc_cli.jobs.reproduce_plots import draw_varsigma_sweep

    rep = _fake_report()
    fig = draw_varsigma_sweep(rep)
    ax1, ax2 = fig.axes[:2]
    swept = [0.001, 0.003, 0.01, 0.03, 0.05, 0.1]
    ticks = [t.get_text() for t in ax1.get_xticklabels()]
    assert ticks == ["0.001\n(paper)", "0.003", "0.01", "0.03", "0.05", "0.1"]
    np.testing.assert_allclose(ax1.get_xticks(), swept)
    by_label = {ln.get_label(): ln for ln in ax1.lines}
    index = {0.001: 0, **{v["varsigma"]: i for i, v in enumerate(rep["variants"], start=1)
                          if not v["options"] and v["varsigma"]}}
    for j, name in enumerate(paper.CONTROLLERS):
        line = by_label[name]
        np.testing.assert_allclose(line.get_xdata(), swept)  # ς only increases along a line
        np.testing.assert_allclose(line.get_ydata(), [0.01 * (index[vs] + 1) for vs in swept])
    rates = [(i, v) for i, v in enumerate(rep["variants"], start=1) if "d_scale" in v["options"]]
    assert len(rates) == 3
    for i, v in rates:
        mark = by_label[v["variant"]]  # its own legend entry, not a point of a line
        assert mark.get_linestyle() == "None" and len(mark.get_xdata()) == 1
        assert mark.get_xdata()[0] == (v["varsigma"] or 0.001)
        assert mark.get_ydata()[0] == pytest.approx(0.01 * (i + 1))
    assert {ln.get_label() for ln in ax2.lines} == set(by_label)
    import matplotlib.pyplot as plt

    plt.close(fig)
