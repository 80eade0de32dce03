"""How often finished ``vntsmc tune`` runs' shipped gains fail on the stress model, on one
large common sample of it.

A run's stress set is 64 draws, so "0 failed on stress" is a coin toss where the shipped
gains fail a fraction ``p`` of the stress model's plants: it holds with probability
``(1 - p)^64``.  This draws ``--draws`` realizations of the stress model (the run's
uncertainty model, every spread times its ``stress_factor``) from a key of its own,
``fold_in(key(--seed), 4)`` (no run's training, validation, test or stress key: those
are ``key(s)`` and its folds 1-3), scores every run's ``tuned_gains.json`` on them with
the run's problem (its validation horizon and settle time, :func:`vntsmc_jax.failures`),
and prints:

* per run: failed draws, the rate with its 95 % Wilson interval, and the probability of
  0 failures in 64 draws at that rate;
* the plants that every run's gains fail, with their parameters and, for each of the
  scenario's presets and each run's constant gains (``constant_gains.json``), whether they
  fail them too;
* for those plants, the first run's gains on them from the scenario's initial state, and
  with the controller's model set to the true plant, and their initial states' offsets;
* for those plants, where ``x2 = x1'`` (``f1(x1, x2) = x2``: the arm), the largest input
  the reference itself needs after the settle time, ``|G⁻¹ (x1d'' - f2(x1d, x1d'))|`` on
  the true plant, against the saturation: a plant whose reference needs more than the
  limit cannot be tracked by any controller; for one that needs less, the limit does not
  rule it out.

    python benchmarks/stress_rate.py RUN [RUN ...] [--draws 1024] [--seed 1000]

``RUN``: ``vntsmc tune`` output folders of one scenario, uncertainty model and stress
factor (their ``summary.json`` and gains files).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from validation_targets import run_job


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate ``k / n``.

    >>> [round(v, 4) for v in wilson(0, 64)]
    [0.0, 0.0566]
    """
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def _failed(pb, gains, real):
    """Failed flags (B,) of ``gains`` on the realizations ``real`` (the problem's window)."""
    import numpy as np

    from vntsmc_jax import failures

    return np.asarray(failures(pb.metrics(gains, real), pb.weights.lost_error).failed)


def _x2_is_rate(scenario) -> bool:
    """Whether ``f1(x1, x2) = x2`` (checked at the initial state and a second point), so that
    the reference's own ``x1d'`` is its ``x2``."""
    import numpy as np

    x1, x2 = np.asarray(scenario.x0.x1, float), np.asarray(scenario.x0.x2, float)
    f1 = scenario.plant.f1
    return all(np.allclose(np.asarray(f1(scenario.true_params, a, b)), b, rtol=0, atol=1e-12)
               for a, b in ((x1, x2), (x1 + 0.3, x2 - 0.7)))


def _feedforward(scenario, real, settle: float, horizon: float):
    """Largest ``|u_ff|`` per DOF (B, n) of the reference on each row's true plant."""
    import jax
    import jax.numpy as jnp

    plant = scenario.plant
    t = jnp.arange(settle, horizon, scenario.sampling_period)

    def one(params):
        def at(tt):
            r = scenario.reference(tt)
            return jnp.linalg.solve(plant.G(params, r.x1d, r.dx1d),
                                    r.ddx1d - plant.f2(params, r.x1d, r.dx1d))

        return jnp.max(jnp.abs(jax.vmap(at)(t)), axis=0)

    return jax.jit(jax.vmap(one))(real.true_params)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--draws", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.draws < 1:
        ap.error(f"--draws must be at least 1, got {a.draws}")
    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()  # float64, as ``vntsmc tune`` runs
    import jax
    import numpy as np

    from tuning.problem import take
    from vntsmc_jax import load_gains, sample_realizations
    from vntsmc_jax.uncertainty import scale_uncertainty

    rows, failed = [], {}
    draws = first = lead = None
    for run in a.runs:
        summary, job, gains = run_job(run)
        cfg = summary["config"]
        sc, pb = job["scenario"], job["problem"]
        key = (cfg["plant"], cfg["stress_factor"])
        if first is None:
            first, lead = key, (job, gains)
            unc = scale_uncertainty(job["uncertainty"], cfg["stress_factor"])
            draws = sample_realizations(unc, jax.random.fold_in(jax.random.key(a.seed), 4),
                                        a.draws, sc)
        elif key != first:
            raise SystemExit(f"{run}: plant and stress factor {key} differ from {first}")
        failed[run] = f = _failed(pb, gains, draws)
        k = int(f.sum())
        lo, hi = wilson(k, a.draws)
        rows.append({"run": str(run), "seed": cfg["seed"], "failed": k, "draws": a.draws,
                     "rate": k / a.draws, "interval": [lo, hi],
                     "p_zero_of_64": (1 - k / a.draws) ** 64,
                     "stress_set_failed": summary["methods"][summary["best_method"]].get(
                         "stress_failed")})
    print(f"{a.draws} draws of the stress model (scale {first[1]:g}), "
          f"key fold_in(key({a.seed}), 4)\n")
    print("| run | seed | failed | rate | 95 % interval | P(0 of 64) at that rate | "
          "the run's own stress set: failed of 64 |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        lo, hi = r["interval"]
        print(f"| {r['run']} | {r['seed']} | {r['failed']} / {r['draws']} | {r['rate']:.2%} | "
              f"[{lo:.2%}, {hi:.2%}] | {r['p_zero_of_64']:.2f} | {r['stress_set_failed']} |")
    every = np.all(np.stack(list(failed.values())), axis=0)
    counts = np.stack(list(failed.values())).sum(axis=0)
    print("\nplants failed by k of the runs: "
          + ", ".join(f"{k}: {int((counts == k).sum())}" for k in range(1, len(a.runs) + 1)))
    idx = np.nonzero(every)[0]
    common = {"rows": idx.tolist()}
    if idx.size:
        job, g0 = lead
        sc, pb = job["scenario"], job["problem"]
        sub = take(draws, idx)
        params = jax.tree_util.tree_map(lambda v: np.asarray(v).tolist(), sub.true_params)
        common["true_params"] = params._asdict() if hasattr(params, "_asdict") else params
        print(f"\nthe {idx.size} plants every run fails (rows {idx.tolist()}), true parameters:")
        for name, v in common["true_params"].items():
            print(f"  {name}: {np.round(np.asarray(v), 4).tolist()}")
        others = {f"preset {k}": g for k, g in sc.gains.items()}
        for run in a.runs:
            path = run / "constant_gains.json"
            if path.exists():
                others[f"{run}: constant gains"] = load_gains(path, n=sc.plant.n)
        common["others_failed"] = {}
        for name, g in others.items():
            fo = _failed(pb, g, sub)
            common["others_failed"][name] = fo.tolist()
            print(f"  {name}: fails {int(fo.sum())} of {idx.size}")
        import jax.numpy as jnp

        x0 = sub.x0._replace(x1=jnp.broadcast_to(sc.x0.x1, sub.x0.x1.shape),
                             x2=jnp.broadcast_to(sc.x0.x2, sub.x0.x2.shape))
        for what, variant in (("the scenario's initial state", sub._replace(x0=x0)),
                              ("the controller's model = the true plant",
                               sub._replace(model_params=sub.true_params))):
            fv = _failed(pb, g0, variant)
            common[what] = fv.tolist()
            print(f"  {a.runs[0]}'s gains, {what}: fails {int(fv.sum())} of {idx.size}")
        x0_off = {"x1(0) - nominal": (np.asarray(sub.x0.x1) - np.asarray(sc.x0.x1)).tolist(),
                  "x2(0) - nominal": (np.asarray(sub.x0.x2) - np.asarray(sc.x0.x2)).tolist()}
        common.update(x0_off)
        for name, v in x0_off.items():
            print(f"  {name}: {np.round(np.asarray(v), 3).tolist()}")
        settle = pb.config.settle_time
        horizon = pb.eval_loop.num_steps * sc.sampling_period
        if _x2_is_rate(sc):
            ff = np.asarray(_feedforward(sc, sub, settle, horizon))
            common["feedforward_max"] = ff.tolist()
            print(f"  largest input the reference needs on [{settle:g}, {horizon:g}] s, per "
                  f"DOF (the limit: {sc.saturation}): {np.round(ff, 1).tolist()}")
    if a.json is not None:
        a.json.write_text(json.dumps({"runs": rows, "common": common}, indent=1))


if __name__ == "__main__":
    main()
