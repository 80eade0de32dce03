"""Batches split over two host (CPU) devices compute what one device does.

One child process with two XLA host devices runs both checks (each new process imports
JAX and compiles its programs anew):

- a study batch sharded over the devices (``vntsmc_jax.shard_batch``) gives the plain
  batch's metrics (1e-12);
- ``TuningProblem(devices=...)`` runs each evaluation call's realizations on the two
  devices (``shard_map``): every metric equals the one-device program's bit for bit, and
  the objective is the same number.
"""

import textwrap

from host_devices import run_on_host_devices

CODE = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    import vntsmc_jax as vj
    from tuning.objective import Weights
    from tuning.parameterization import parameterize
    from tuning.problem import TuningProblem
    assert len(jax.devices()) == 2
    sc = vj.get_scenario("arm")
    unc = vj.default_uncertainty(sc)

    # a sharded study batch
    r = vj.sample_realizations(unc, jax.random.key(0), 5, sc)
    loop = vj.study_loop(sc, "AVNTSMC", horizon=0.05)
    cfg = vj.MetricsConfig(settle_time=0.01)
    f = jax.jit(lambda g, r: vj.batch_metrics(loop, g, r, cfg))
    g = sc.gains["AVNTSMC"]
    plain = f(g, r)
    sharded, valid = vj.shard_batch(r)
    assert len(sharded.x0.x1.sharding.device_set) == 2
    out = vj.unpad(f(g, sharded), valid)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(out)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    print("sharded study batch OK")

    # the tuning problem's evaluation split over the devices
    g = sc.gains["AVNTSMC"]._replace(varsigma=jnp.full(2, 0.05))
    tr = vj.sample_realizations(unc, jax.random.key(0), 2, sc)
    va = vj.sample_realizations(unc, jax.random.key(1), 4, sc)
    kw = dict(weights=Weights(settle_time=0.01), train_horizon=0.04, validate_horizon=0.06)
    one = TuningProblem(sc, parameterize(g), tr, va, **kw)
    two = TuningProblem(sc, parameterize(g), tr, va, devices=jax.devices(), **kw)
    assert two.devices == tuple(jax.devices()) and one.devices == ()
    a, b = one.metrics(g), two.metrics(g)
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
    assert one.objective(g)[0] == two.objective(g)[0]
    print("split evaluation OK")
""")


def test_sharded_study_batch_and_split_evaluation_on_two_host_devices():
    run_on_host_devices(CODE)
