"""Cost of the bench's gradient over its forward, for variants of the differentiated step.

The program is the one ``vntsmc bench`` times (``value_and_grad`` of the mean settled RMS
error of AVNTSMC on the arm over a batch, the batch sharded over the host devices); each
variant switches a trace-time flag of the library, is traced and compiled anew, and the
variants' calls alternate in rounds (like with like on a shared machine).  Printed per
variant: the best forward and ``value_and_grad`` seconds, their ratio, the gradient's compile
(wall and CPU seconds of the process: trace, lower, XLA), XLA's peak bytes and
the largest relative difference of its gradient from the first variant's.

Variants:

* ``plain``: the library's defaults;
* ``no-checkpoint``: the blocks not rematerialized (every sample's residuals kept: memory
  ``O(B N)``, for small batches and horizons only), the bound of what recomputation costs.

(Two variants were measured once and dropped, ``docs/measurements.md``: every sample of a
checkpointed block rematerialized as well, ``jax.checkpoint`` around the sample, and
closed-form derivatives of the sliding surface's fractional powers, which saved nothing
measurable and were removed from the library.)

    python benchmarks/gradient_cost.py --batch 1024 --horizon 0.2 --rounds 5

``--count`` prints instead how many operations (jaxpr equations, those of nested calls
included) one sample's controller step and plant step (RK4) take forward, and forward plus
reverse (``jax.vjp`` and its pullback), for one realization: where a hand-written
derivative could save work.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--horizon", type=float, default=0.5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--variants", default="plain")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--count", action="store_true", help="operation counts, no timing")
    args = ap.parse_args(argv)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               f" --xla_force_host_platform_device_count={args.host_devices}")
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import functools

    from vntsmc_cli.jobs.bench import bench_uncertainty
    from vntsmc_jax import (
        MetricsConfig,
        _batch,
        batch_metrics,
        get_scenario,
        sample_realizations,
        shard_batch,
        study_loop,
    )

    flags = {"plain": {},
             "no-checkpoint": {(_batch, "drive"): functools.partial(_batch.drive,
                                                                    checkpoint=False)}}
    names = args.variants.split(",")
    sc = get_scenario("arm")
    _, unc = bench_uncertainty(sc)
    gains = jax.tree.map(lambda v: jnp.asarray(v, jnp.float64), sc.gains["AVNTSMC"])
    loop = study_loop(sc, gains, horizon=args.horizon)
    config = MetricsConfig(settle_time=min(1.5, 0.5 * args.horizon))
    real, nv = shard_batch(sample_realizations(unc, jax.random.key(1), args.batch, sc))
    nv = jnp.asarray(nv, jnp.int32)

    def loss(g, r, num_valid):
        m = batch_metrics(loop, g, r, config)
        valid = jnp.arange(m.diverged.shape[0]) < num_valid
        w = (valid & ~m.diverged).astype(m.rms_error.dtype)
        return jnp.sum(w * jnp.sum(m.rms_error_settled, axis=-1)) / jnp.maximum(jnp.sum(w), 1.0)

    if args.count:
        print(json.dumps(_counts(loop, gains, real), indent=1))
        return
    progs = {}
    for name in names:
        saved = {key: getattr(*key) for key in flags[name]}
        for (mod, attr), v in flags[name].items():
            setattr(mod, attr, v)
        jax.clear_caches()  # no trace of another variant reused
        t, c = time.perf_counter(), time.process_time()
        vg = jax.jit(jax.value_and_grad(loss)).lower(gains, real, nv).compile()
        compile_s, compile_cpu_s = time.perf_counter() - t, time.process_time() - c
        fwd = jax.jit(loss).lower(gains, real, nv).compile()
        for (mod, attr), v in saved.items():
            setattr(mod, attr, v)
        ma = vg.memory_analysis()
        peak = int(ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes)
        progs[name] = {"vg": vg, "fwd": fwd, "compile_s": compile_s,
                       "compile_cpu_s": compile_cpu_s, "peak": peak,
                       "forward_s": float("inf"), "grad_s": float("inf")}
        print(f"compiled {name}: {compile_s:.1f} s", file=sys.stderr, flush=True)

    def timed(fn):
        t = time.perf_counter()
        jax.block_until_ready(fn(gains, real, nv))
        return time.perf_counter() - t

    for _ in range(args.rounds):
        for name in names:
            p = progs[name]
            p["forward_s"] = min(p["forward_s"], timed(p["fwd"]))
            p["grad_s"] = min(p["grad_s"], timed(p["vg"]))
    ref_val, ref_grad = progs[names[0]]["vg"](gains, real, nv)
    ref_fwd = progs[names[0]]["fwd"](gains, real, nv)
    out = []
    for name in names:
        p = progs[name]
        val, grad = p["vg"](gains, real, nv)
        # relative to each gain's largest gradient component
        rel = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))) /
                        max(float(np.max(np.abs(np.asarray(b)))), 1e-300))
                  for a, b in zip(jax.tree.leaves(grad), jax.tree.leaves(ref_grad), strict=True))
        out.append({"variant": name, "batch": args.batch, "horizon": args.horizon,
                    "forward_s": p["forward_s"], "value_and_grad_s": p["grad_s"],
                    "grad_over_forward": p["grad_s"] / p["forward_s"],
                    "grad_compile_s": p["compile_s"], "grad_compile_cpu_s": p["compile_cpu_s"],
                    "grad_peak_bytes": p["peak"],
                    "loss_identical": bool(np.asarray(p["fwd"](gains, real, nv))
                                           == np.asarray(ref_fwd)) and float(val) == float(ref_val),
                    "loss_diff": float(val) - float(ref_val), "grad_max_rel_diff": rel})
    print(json.dumps(out, indent=1))


def _counts(loop, gains, real) -> dict:
    """Jaxpr equations of one sample's controller and plant steps (module docs)."""
    import jax
    import jax.extend.core as jex
    import jax.numpy as jnp

    from vntsmc_jax._integrators import make_integrator

    row = jax.tree.map(lambda v: v[0], (real.true_params, real.model_params, real.x0))
    tp, mp, x0 = row
    carry = loop.init(gains, x0)
    ref = loop.reference(jnp.asarray(0.01))

    def controller(g, c, x):
        u, state, _ = loop.controller.step(g, c, x, ref, mp, loop.sampling_period)
        return u, state

    def plant(x, u, p):
        field = lambda xs, tau: loop.plant.dynamics(p, xs, u)  # noqa: E731
        return make_integrator(field, loop.sampling_period, loop.integrator,
                               loop.substeps)(x, 0.0)

    def flat(jaxpr) -> int:  # equations, those of nested jaxprs (custom_jvp, pjit) included
        n = 0
        for eqn in jaxpr.eqns:
            subs = [v for v in eqn.params.values()
                    if isinstance(v, (jex.Jaxpr, jex.ClosedJaxpr))]
            n += sum(flat(getattr(v, "jaxpr", v)) for v in subs) if subs else 1
        return n

    def count(f, *a):
        def both(*b):
            out, pull = jax.vjp(f, *b)
            return pull(jax.tree.map(jnp.ones_like, out))
        return {"forward": flat(jax.make_jaxpr(f)(*a).jaxpr),
                "forward_and_reverse": flat(jax.make_jaxpr(both)(*a).jaxpr)}

    out = {"plant_rk4": count(plant, carry.x, jnp.zeros(loop.plant.n), tp)}
    out["controller"] = count(controller, gains, carry.ctrl, carry.x)
    return out


if __name__ == "__main__":
    main()
