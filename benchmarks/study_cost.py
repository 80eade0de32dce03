"""The study's forward against the disturbance-free forward, in alternating rounds.

``vntsmc bench``'s ``study_over_forward`` is the best of two or three calls of each; on a
shared machine that drifts by 2x from minute to minute, more rounds are needed.  This
script compiles the bench's forward (AVNTSMC on the arm, no disturbance) and the study's
(the scenario's full default uncertainty model: payload, sinusoidal and band-limited
disturbance advanced by rotation), optionally the study with the disturbance evaluated
directly at every stage, and alternates their calls ``--rounds`` times.  Printed: the best
seconds of each and the ratio forward / variant (the bench's ``study_over_forward`` for the
rotation).

    python benchmarks/study_cost.py --batch 256 --horizon 4 --rounds 4
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--horizon", type=float, default=4.0)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--direct", action="store_true", help="also the direct disturbance")
    ap.add_argument("--host-devices", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               f" --xla_force_host_platform_device_count={args.host_devices}")
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

    import jax

    jax.config.update("jax_enable_x64", True)
    from vntsmc_cli.jobs.bench import bench_uncertainty
    from vntsmc_jax import (
        MetricsConfig,
        batch_metrics,
        get_scenario,
        sample_realizations,
        shard_batch,
        study_loop,
    )
    from vntsmc_jax.uncertainty import disturbance_torque

    sc = get_scenario("arm")
    base, unc = bench_uncertainty(sc)
    gains = sc.gains["AVNTSMC"]
    config = MetricsConfig(settle_time=min(1.5, 0.5 * args.horizon))
    real, _ = shard_batch(sample_realizations(unc, jax.random.key(1), args.batch, sc))
    real_u, _ = shard_batch(sample_realizations(base, jax.random.key(1), args.batch, sc))
    loops = {"forward": (study_loop(sc, gains, horizon=args.horizon), real),
             "study": (study_loop(sc, gains, horizon=args.horizon, disturbance=disturbance_torque,
                                  measurement_noise=base.has_measurement_noise), real_u)}
    if args.direct:
        loops["study_direct"] = (study_loop(sc, gains, horizon=args.horizon,
                                            disturbance=disturbance_torque.direct,
                                            measurement_noise=base.has_measurement_noise), real_u)
    progs = {}
    for name, (loop, r) in loops.items():
        fn = jax.jit(lambda g, r, loop=loop: batch_metrics(loop, g, r, config))
        progs[name] = (fn.lower(gains, r).compile(), r)
    best = {name: float("inf") for name in progs}
    for _ in range(args.rounds):
        for name, (c, r) in progs.items():
            t = time.perf_counter()
            jax.block_until_ready(c(gains, r))
            best[name] = min(best[name], time.perf_counter() - t)
    steps = loops["forward"][0].num_steps
    print(json.dumps({"batch": args.batch, "horizon": args.horizon, "steps": steps,
                      "rounds": args.rounds, "seconds": best,
                      "forward_over": {k: best["forward"] / v for k, v in best.items()}},
                     indent=1))


if __name__ == "__main__":
    main()
