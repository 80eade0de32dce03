"""One run, every consumer: the study, the tuner and the reproduction report the same metrics.

The run is simulated once recorded (``ClosedLoop``), and its metrics are computed by
the study's batched streaming path (``batch_metrics``), by the tuner's problem
(``TuningProblem.metrics`` and its objective terms), by the reproduction report
(``controller_metrics``) and from the recording (``trajectory_metrics``).

No deterministic window is involved (with ς = 0.02 the loop is still chaotic on longer
horizons): the consumers run the same arithmetic on the same trajectory, so they agree to
round-off on any horizon, inside the loop's deterministic window or past it.
"""

import jax
import jax.numpy as jnp
import numpy as np

from tuning.objective import Weights, loss_terms
from tuning.parameterization import parameterize
from tuning.problem import TuningProblem, take
from vntsmc_cli.jobs.reproduce import controller_metrics
from vntsmc_jax import MetricsConfig, batch_metrics, get_scenario, study_loop, trajectory_metrics
from vntsmc_jax.uncertainty import default_uncertainty, sample_realizations

SETTLE = 0.05
H = 0.2


def test_study_tuner_and_reproduction_agree_on_one_run():
    sc = get_scenario("arm")
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.02))
    r = sample_realizations(default_uncertainty(sc), jax.random.key(3), 2, sc)
    cfg = MetricsConfig(settle_time=SETTLE)
    loop = study_loop(sc, g, horizon=H)
    study = batch_metrics(loop, g, r, cfg)
    w = Weights(settle_time=SETTLE)
    pb = TuningProblem(sc, parameterize(g), r, r, weights=w, train_horizon=H, validate_horizon=H)
    tuner = pb.metrics(g, r, "validate")
    for b in range(2):
        real = take(r, b)
        tr = loop(g, real.true_params, real.model_params, real.x0, real.disturbance_params)
        rec = trajectory_metrics(tr.e, tr.u, tr.u_raw, sampling_period=sc.sampling_period,
                                 saturation=sc.saturation, config=cfg)
        rep = controller_metrics(np.asarray(tr.t), np.asarray(tr.e), np.asarray(tr.u),
                                 u_raw=np.asarray(tr.u_raw))
        for name in study._fields:
            a = np.asarray(getattr(study, name))[b]
            np.testing.assert_allclose(np.asarray(getattr(tuner, name))[b], a, rtol=1e-12,
                                       err_msg=name)
            np.testing.assert_allclose(np.asarray(getattr(rec, name)), a, rtol=1e-9, atol=1e-12,
                                       err_msg=name)
        # The report's names for the same quantities (its transient ends at 1.5 s, past
        # this horizon, so its settled-window entries are undefined here).
        np.testing.assert_allclose(rep["torque_tv_per_s"], np.asarray(study.torque_variation)[b],
                                   rtol=1e-9)
        np.testing.assert_allclose(rep["peak_torque"], np.asarray(study.peak_torque)[b])
        np.testing.assert_allclose(rep["saturated_fraction"],
                                   np.asarray(study.saturated_fraction)[b])
    # The tuner's objective is a function of those metrics.
    mine = loss_terms(study, w)
    np.testing.assert_allclose(np.asarray(mine["tracking"]),
                               w.tracking * w.tracking_scale * np.log1p(
                                   np.asarray(study.mse_settled).sum(-1) / w.tracking_scale),
                               rtol=1e-12)
