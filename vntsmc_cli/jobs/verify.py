"""The ``vntsmc verify`` job: the worst plant of fixed gains over the uncertainty box.

Stages: check everything (the spec, the output folder, the scenario, the gains file against
the scenario's plant and laws, the uncertainty model, the ``--fix`` names against the box)
before any work; compile the forward and gradient programs (timed apart); the sensitivity
at the box's centre; each method at the same budget (:func:`tuning.attack.run_attack`);
then ``verify.json``, ``report.md`` and the figures (``timings`` in ``verify.json``: the
seconds of each stage).  Returns the exit status: 1 when some method found a failing plant,
else 0.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .specs import VerifySpec

__all__ = ["prepare", "verify_job"]


def prepare(spec: VerifySpec):
    """Everything the attack needs, checked: ``(scenario, gains, box, target, fixed)``.

    Raises ``ValueError`` / ``FileNotFoundError`` (exit 2) for an unknown plant, a gains
    file of another plant or law, a bad uncertainty file, an unknown ``--fix`` name.
    """
    import vntsmc_jax as vj
    from tuning.attack import attack_target
    from vntsmc_jax.uncertainty import load_uncertainty, uncertainty_box

    spec.check()
    sc = vj.get_scenario(spec.plant)
    try:
        gains = vj.load_gains(spec.gains, n=sc.plant.n)
    except vj.GainsError as exc:
        raise ValueError(f"--gains {spec.gains}: {exc} (plant {sc.name!r} has "
                         f"{sc.plant.n} degrees of freedom)") from exc
    u = None if spec.config is None else load_uncertainty(spec.config, sc)
    box = uncertainty_box(sc, u, scale=spec.scale)
    fixed = spec.fixed()
    target = attack_target(sc, gains, box, horizon=spec.horizon, settle_time=spec.settle_time,
                           fixed=fixed)
    return sc, gains, box, target, fixed


def _trajectory(sc, gains, target, z):
    import jax

    import vntsmc_jax as vj
    from vntsmc_jax.uncertainty import realization

    steps = int(round(target.horizon / sc.sampling_period))
    every = max(1, steps // 2000)
    while steps % every:
        every -= 1
    loop = vj.study_loop(sc, gains, horizon=target.horizon, record_every=every,
                         measurement_noise=target.loop.measurement is not None)
    r = realization(target.box, target.apply_fixed(z))
    tr = vj.batch_trajectories(loop, gains, jax.tree.map(lambda v: v[None], r))
    return {"t": np.asarray(tr.t[0]), "e": np.asarray(tr.e[0]), "u": np.asarray(tr.u[0])}


def _report(d: dict) -> str:
    w = d["worst"]
    lines = [f"# vntsmc verify: {d['gains_file']} on {d['plant']}, scale {d['scale']:g}", ""]
    verdict = ("**A failing plant was found**" if d["failed"]
               else "**No failing plant was found**")
    lines += [f"{verdict} (exit status {1 if d['failed'] else 0}): worst badness "
              f"{w['badness']:.4g} by `{w['method']}` "
              f"({'diverged' if w['diverged'] else 'lost tracking' if w['failed'] else 'tracks'}"
              f"); worst error after {d['settle_time']:g} s = "
              f"{w['worst_error']:.4g} {d['x1_unit']} against lost_error "
              f"{d['lost_error']:g}.", "",
              f"Badness = log(max error after the settle time / lost_error); > 0 fails, "
              f"{d['diverged_badness']:g} = diverged.  Box of {d['dim']} coordinates, "
              f"horizon {d['horizon']:g} s, seed {d['seed']}, budget "
              f"{d['budget_evals']:g} evaluations per method (a gradient counts "
              f"{d['grad_cost']:g}; measured in this run: {d['grad_cost_measured']['ratio']:.3g} at "
              f"equal batch, {d['grad_cost_measured']['per_realization_ratio']:.3g} per plant "
              f"at the methods' batch sizes).",
              f"Centre of the box (z = 0): badness {d['centre_badness']:.4g}.", "",
              "| method | worst badness | fails | first failure (evals) | evals | search s |",
              "| --- | --- | --- | --- | --- | --- |"]
    for name, r in d["methods"].items():
        ff = "-" if r["first_failure"] is None else f"{r['first_failure']:g}"
        lines.append(f"| {name} | {r['badness']:.4g} | {'yes' if r['failed'] else 'no'} | "
                     f"{ff} | {r['evals']:g} | {r['seconds']:.1f} |")
    tm = d["timings"]
    lines += ["", f"Compilation {d['compile_seconds']:.1f} s (not in the search times); job "
              f"{tm['job']:.1f} s, of which the trajectories and figures "
              f"{tm['figures']:.1f} s.", "",
              "## The worst plant", ""]
    top = sorted(w["named"], key=lambda k: -abs(w["named_z"][k]))
    lines += ["| coordinate | z | value |", "| --- | --- | --- |"]
    lines += [f"| {k} | {w['named_z'][k]:+.3f} | {w['named'][k]} |" for k in top]
    lines += ["", "Its physical values (true parameters, initial state, disturbance) are in "
              "`verify.json` under `worst.physical`.", ""]
    if d["figures"]:
        lines += ["![trajectory](verify_trajectory.png)", "", "![curves](verify_curves.png)",
                  "", "![sensitivity](verify_sensitivity.png)", ""]
    return "\n".join(lines)


def verify_job(spec: VerifySpec) -> int:
    """Run the job (module docs); returns the exit status (0 none failed, 1 one failed)."""
    from tuning.attack import (
        DIVERGED_BADNESS,
        METHODS,
        AttackOptions,
        evaluate,
        measure_grad_cost,
        run_attack,
        sensitivity,
        value_and_grad,
    )
    from tuning.progress import default_meter
    from vntsmc_jax.io import atomic_write_text, dumps
    from vntsmc_jax.uncertainty import describe, physical

    sc, gains, box, target, fixed = prepare(spec)
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    opt = AttackOptions()
    t_job = time.perf_counter()
    t0 = time.perf_counter()
    evaluate(target, gains, np.zeros((opt.chunk, box.dim)))
    value_and_grad(target, gains, np.zeros((opt.starts, box.dim)))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cost = measure_grad_cost(target, gains, opt.starts, repeats=1, forward_batch=opt.chunk,
                             warm=True)
    sens = sensitivity(target, gains, batch=opt.starts)
    timings = {"compile": compile_s, "cost_and_sensitivity": time.perf_counter() - t0}
    meter = default_meter(spec.progress)
    results = {}
    for m in spec.methods:
        assert m in METHODS
        t0 = time.perf_counter()
        results[m] = run_attack(target, gains, m, budget_evals=spec.budget_evals,
                                seed=spec.seed, falsify=spec.falsify, options=opt,
                                meter=meter)
        timings[f"attack_{m}"] = time.perf_counter() - t0
    best = max(results.values(), key=lambda r: r.badness)
    z = target.apply_fixed(best.z)
    # the worst error of the worst plant, from its badness (b = log(worst / lost_error))
    worst_error = (math.inf if best.diverged
                   else float(target.lost_error * math.exp(best.badness)))
    named = describe(box, z)
    d = {
        "command": "vntsmc verify", "gains_file": str(spec.gains), "plant": sc.name,
        "scale": spec.scale, "seed": spec.seed, "budget_evals": float(spec.budget_evals),
        "methods_run": list(spec.methods), "falsify": spec.falsify, "fixed": fixed,
        "horizon": target.horizon, "settle_time": target.config.settle_time,
        "lost_error": target.lost_error, "x1_unit": sc.x1_unit, "dim": box.dim,
        "names": list(box.names), "diverged_badness": DIVERGED_BADNESS,
        "grad_cost": opt.grad_cost, "grad_cost_measured": cost,
        "compile_seconds": compile_s, "centre_badness": sens["badness"],
        "nominal_badness": sens["badness"],
        "sensitivity": sens["gradient"],
        "failed": any(r.failed for r in results.values()),
        "worst": {"method": best.method, "badness": best.badness, "failed": best.failed,
                  "diverged": best.diverged, "lost": best.lost,
                  "worst_error": worst_error if math.isfinite(worst_error) else None,
                  "z": [float(v) for v in z], "named": named,
                  "named_z": dict(zip(box.names, map(float, z), strict=True)),
                  "physical": physical(box, z)},
        "methods": {k: r.to_dict() for k, r in results.items()},
        "figures": bool(spec.figures),
        "timings": timings,
    }
    t0 = time.perf_counter()
    if spec.figures:
        from .verify_plots import plot_curves, plot_sensitivity, plot_trajectories

        info = {"title": f"{Path(spec.gains).name} on {sc.name}, scale {spec.scale:g}, "
                         f"seed {spec.seed}",
                "dof_labels": sc.dof_labels(), "lost_error": target.lost_error,
                "settle_time": target.config.settle_time, "x1_unit": sc.x1_unit,
                "u_unit": sc.u_unit, "centre_badness": sens["badness"]}
        runs = {f"worst (b = {best.badness:.3g})": _trajectory(sc, gains, target, z),
                f"centre z = 0 (b = {sens['badness']:.3g})":
                    _trajectory(sc, gains, target, np.zeros(box.dim))}
        plot_trajectories(runs, out, info)
        plot_curves(d["methods"], out, info)
        plot_sensitivity(sens["gradient"], out, info)
    timings["figures"] = time.perf_counter() - t0
    timings["job"] = time.perf_counter() - t_job
    atomic_write_text(out / "report.md", _report(d))
    atomic_write_text(out / "verify.json", dumps(d, indent=1))  # last: the finished marker
    return 1 if d["failed"] else 0
