"""Attack efficiency: gradient ascent, random sampling and CMA-ES over the uncertainty box at
equal evaluations (issue 25's targets), on cases of (gains, scale, attack seed).

    python benchmarks/attack_efficiency.py --out results/attack_efficiency \\
        [--presets] [--preset-scales S ...] [--runs DIR ...] [--gains NAME=FILE ...] \\
        [--scales 1 1.5 2] [--seeds 0 1] [--budget-evals 480] [--probe 512] [--horizon S] \\
        [--option KEY=VALUE ...] [--costs-only]
    python benchmarks/attack_efficiency.py --merge A.json B.json --out DIR

Gains: ``--presets`` (the paper's four), ``--runs``: the folders of ``vntsmc tune`` runs (each
gives its constant-stage gains, ``constant_gains.json``, as ``<folder>:constant`` and its
shipped schedule, ``tuned_gains.json``, as ``<folder>:schedule``), ``--gains NAME=FILE``.

For each case every method gets the same budget (forward rollouts of one plant; a gradient
counts ``tuning.attack.GRAD_COST``; ``--option`` changes an ``AttackOptions`` field).  The
grad/forward cost is measured per gains and scale at the methods' batch sizes
(:func:`tuning.attack.measure_grad_cost`) and recorded beside it; ``--costs-only`` does that
alone (two repeats, the minimum) and prints the median, the measurement ``GRAD_COST`` is
set from.  The programs are compiled once per law (the scale is an argument of the programs);
the compile seconds are recorded apart and no search time includes them.

How rare a failing plant is, per (gains, scale), is judged apart from the methods: a probe
of ``--probe`` uniform plants (its own seed) estimates the failing fraction ``p``; a failure
is **rare** where ``0 < p < 1 / 100`` or the probe finds none but a method does (random
sampling expects more than 100 evaluations to meet one).  Written:
``attack_efficiency.json`` (every run: worst badness, evaluations and seconds to the first
failure, curves; the probes; the measured costs) and ``attack_efficiency.md``:

* per case, each method's worst badness at the full budget and evaluations to the first
  failure (wall seconds beside), and the worst badness at equal wall time (each method's
  curve read at the shortest search of the case);
* where no method found a failing plant: the gradient attack's wins over each baseline
  (worst badness at least the baseline's), and a paired bootstrap 95 % interval of the
  median difference, at equal evaluations and at equal wall time;
* where a failure is rare: the median ratio of evaluations (and of seconds) to the first
  failure, baseline over gradient.

A method that never finds a failure within the budget is counted at the budget (a lower
bound of its cost), and said so.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

RARE = 0.01  # a failing fraction below this: random sampling expects > 100 evaluations
PROBE_SEED = 2**20  # the probe's draws, apart from every attack seed


def _paired_bootstrap(diff, reps=10000, seed=0):
    diff = np.asarray(diff, float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(diff), (reps, len(diff)))
    med = np.median(diff[idx], axis=1)
    return float(np.median(diff)), float(np.quantile(med, 0.025)), float(np.quantile(med, 0.975))


def _gains_of(args, vj, sc) -> dict:
    gains = {}
    if args.presets:
        gains.update({f"paper-{k}": v for k, v in sc.gains.items()})
    for d in args.runs:
        d = Path(d)
        for label, f in (("constant", "constant_gains.json"), ("schedule", "tuned_gains.json")):
            path = d / f
            if not path.is_file():
                raise SystemExit(f"--runs {d}: no {f} (a finished vntsmc tune run folder?)")
            gains[f"{d.name}:{label}"] = vj.load_gains(path, n=sc.plant.n)
    for item in args.gains:
        name, _, path = item.partition("=")
        if not name or not path:
            raise SystemExit(f"--gains {item!r}: expected NAME=FILE")
        gains[name] = vj.load_gains(path, n=sc.plant.n)
    if not gains:
        raise SystemExit("no gains: give --presets, --runs or --gains")
    return gains


def merge(paths, out: Path) -> int:
    """``--merge``: the table of earlier run files (later runs replace earlier ones of the
    same gains, scale, seed and method; probes and costs of every file)."""
    runs, costs, probes, budget, options = {}, [], {}, None, []
    for path in paths:
        d = json.loads(Path(path).read_text())
        for r in d["runs"]:
            runs[(r["gains"], r["scale"], r["seed"], r["method"])] = r
        costs += d["grad_cost_measured"]
        probes.update({(p["gains"], p["scale"]): p for p in d["probes"]})
        if budget not in (None, d["budget_evals"]):
            raise SystemExit(f"--merge: {path} has budget {d['budget_evals']:g}, not {budget:g}")
        budget = d["budget_evals"]
        options.append(d["options"])
    rows = list(runs.values())
    methods = list(dict.fromkeys(r["method"] for r in rows))
    out.mkdir(parents=True, exist_ok=True)
    text = table(rows, costs, list(probes.values()), budget, methods,
                 " then ".join(map(str, options)))
    text += "\nMerged from: " + ", ".join(map(str, paths)) + "\n"
    (out / "attack_efficiency.md").write_text(text)
    print(text)
    return 0


def _probe(target, g, n, chunk, evaluate):
    rng = np.random.default_rng(PROBE_SEED)
    z = rng.uniform(-1.0, 1.0, (int(n), target.box.dim))
    b = np.concatenate([evaluate(target, g, z[i:i + chunk])[0] for i in range(0, len(z), chunk)])
    return {"plants": int(n), "failing": int(np.sum(b > 0)), "fraction": float(np.mean(b > 0)),
            "worst": float(np.max(b))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/attack_efficiency")
    p.add_argument("--gains", action="append", default=[], metavar="NAME=FILE")
    p.add_argument("--runs", nargs="+", default=[], metavar="DIR",
                   help="vntsmc tune run folders: their constant_gains.json and tuned_gains.json")
    p.add_argument("--presets", action="store_true", help="the paper's four presets too")
    p.add_argument("--preset-scales", type=float, nargs="+", default=None,
                   help="the presets' scales (default: --scales)")
    p.add_argument("--scales", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--budget-evals", type=float, default=480)
    p.add_argument("--probe", type=int, default=512, help="uniform plants judging rarity")
    p.add_argument("--horizon", type=float, default=None)
    p.add_argument("--methods", default="gradient,random,cmaes")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="an AttackOptions field for every method (e.g. steps=8)")
    p.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                   help="run nothing: the table of earlier attack_efficiency.json files, a "
                        "later file's runs replacing an earlier one's of the same (gains, "
                        "scale, seed, method): a variant of one method against the same "
                        "baselines")
    p.add_argument("--costs-only", action="store_true",
                   help="compile and measure the grad/forward cost per gains and scale only")
    args = p.parse_args(argv)
    if args.merge:
        return merge(args.merge, Path(args.out))

    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()
    import vntsmc_jax as vj
    from tuning.attack import (
        GRAD_COST,
        AttackOptions,
        attack_target,
        evaluate,
        measure_grad_cost,
        run_attack,
        value_and_grad,
    )
    from vntsmc_jax.uncertainty import uncertainty_box

    sc = vj.get_scenario("arm")
    gains = _gains_of(args, vj, sc)
    methods = args.methods.split(",")
    opt = AttackOptions()
    for item in args.option:
        k, _, v = item.partition("=")
        if k not in opt._fields:
            raise SystemExit(f"--option {item!r}: AttackOptions has {', '.join(opt._fields)}")
        opt = opt._replace(**{k: type(getattr(opt, k))(v)})
    opt.check()
    if args.probe < 1 or args.probe % opt.chunk:
        raise SystemExit(f"--probe must be a positive multiple of {opt.chunk}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs, costs, probes, compiles = [], [], [], []
    t_all = time.perf_counter()
    name = "attack_costs.json" if args.costs_only else "attack_efficiency.json"

    def save():
        vj.io.atomic_write_text(out / name, vj.io.dumps(
            {"runs": runs, "grad_cost": GRAD_COST, "grad_cost_measured": costs,
             "probes": probes, "compiles": compiles, "budget_evals": args.budget_evals,
             "horizon": args.horizon, "options": opt._asdict(), "argv": sys.argv[1:],
             "seconds": time.perf_counter() - t_all}, indent=1))

    for gname, g in gains.items():
        preset = args.presets and gname.startswith("paper-")
        for scale in (args.preset_scales or args.scales) if preset else args.scales:
            box = uncertainty_box(sc, scale=scale)
            target = attack_target(sc, g, box, horizon=args.horizon)
            t0 = time.perf_counter()
            evaluate(target, g, np.zeros((opt.chunk, box.dim)))
            value_and_grad(target, g, np.zeros((opt.starts, box.dim)))
            compiles.append({"gains": gname, "scale": scale, "program": str(target.program),
                             "seconds": time.perf_counter() - t0})
            c = measure_grad_cost(target, g, opt.starts, repeats=2 if args.costs_only else 1,
                                  forward_batch=opt.chunk)
            c["gains"], c["scale"] = gname, scale
            costs.append(c)
            if args.costs_only:
                print(f"{gname} scale {scale:g}: first call {compiles[-1]['seconds']:.1f} s, "
                      f"grad/forward per plant {c['per_realization_ratio']:.2f}", flush=True)
                continue
            pr = _probe(target, g, args.probe, opt.chunk, evaluate)
            pr["gains"], pr["scale"] = gname, scale
            probes.append(pr)
            print(f"{gname} scale {scale:g}: first call {compiles[-1]['seconds']:.1f} s, grad/"
                  f"forward per plant {c['per_realization_ratio']:.2f}, probe {pr['failing']}/"
                  f"{pr['plants']} fail", flush=True)
            for seed in args.seeds:
                for m in methods:
                    r = run_attack(target, g, m, budget_evals=args.budget_evals, seed=seed,
                                   options=opt)
                    row = {"gains": gname, "scale": scale, "seed": seed, **r.to_dict()}
                    runs.append(row)
                    print(f"{gname} scale {scale:g} seed {seed} {m}: worst {r.badness:.4g} "
                          f"first failure {r.first_failure} ({r.seconds:.1f} s)", flush=True)
                save()
    save()
    if args.costs_only:
        r = [c["per_realization_ratio"] for c in costs]
        print(f"grad/forward per plant: median {np.median(r):.3g}, range [{min(r):.3g}, "
              f"{max(r):.3g}] over {len(r)} (gains, scale); GRAD_COST is {GRAD_COST:g}")
        return 0
    (out / "attack_efficiency.md").write_text(table(runs, costs, probes, args.budget_evals,
                                                    methods, opt._asdict()))
    return 0


def best_at(r, seconds):
    """Worst badness a run had found by ``seconds`` of its search (-inf: none yet)."""
    t = np.asarray(r["curve_seconds"], float)
    b = np.asarray(r["curve_best"], float)
    ok = t <= seconds + 1e-12
    return float(b[ok][-1]) if np.any(ok) else -np.inf


def table(runs, costs, probes, budget, methods, options=None) -> str:
    cases = {}
    for r in runs:
        cases.setdefault((r["gains"], r["scale"], r["seed"]), {})[r["method"]] = r
    prob = {(p["gains"], p["scale"]): p for p in probes}
    ratios = [c["per_realization_ratio"] for c in costs]
    lines = [f"# Attack efficiency (budget {budget:g} evaluations per method)", "",
             f"Grad/forward cost per plant at the methods' batch sizes, measured per gains and "
             f"scale ({len(costs)}): median {np.median(ratios):.3g}, range "
             f"[{min(ratios):.3g}, {max(ratios):.3g}].", "",
             f"Options of the runs made here: {options}.", "",
             "Cells: worst badness / evaluations to the first failure / search seconds; "
             "`@t`: worst badness at the case's shortest search time t.", "",
             "| gains | scale | probe fails | seed | t (s) | " + " | ".join(
                 f"{m} | {m} @t" for m in methods) + " |",
             "| --- | --- | --- | --- | --- | " + " | ".join("--- | ---" for _ in methods)
             + " |"]
    for (g, s, seed), ms in cases.items():
        t = min(ms[m]["seconds"] for m in methods if m in ms)
        pr = prob.get((g, s))
        cells = []
        for m in methods:
            r = ms.get(m)
            if r is None:
                cells.append("- | -")
                continue
            ff = "none" if r["first_failure"] is None else f"{r['first_failure']:g}"
            cells.append(f"{r['badness']:.3g} / {ff} / {r['seconds']:.1f} | "
                         f"{best_at(r, t):.3g}")
        pf = "-" if pr is None else f"{pr['failing']}/{pr['plants']}"
        lines.append(f"| {g} | {s:g} | {pf} | {seed} | {t:.1f} | " + " | ".join(cells) + " |")
    lines += ["", "## Targets", ""]
    if "gradient" not in methods:
        return "\n".join(lines) + "\n"
    lines += judge(cases, prob, budget, methods)
    return "\n".join(lines) + "\n"


def judge(cases, prob, budget, methods) -> list:
    """The two targets' lines (module docs)."""
    lines = []
    nofail = [ms for ms in cases.values() if all(not ms[m]["failed"] for m in methods)]
    for base in [m for m in methods if m != "gradient"]:
        if not nofail:
            lines.append(f"* no case without a failing plant: the first target (vs {base}) "
                         "cannot be judged here")
            continue
        for view in ("equal evaluations", "equal wall time"):
            if view == "equal evaluations":
                diff = [ms["gradient"]["badness"] - ms[base]["badness"] for ms in nofail]
            else:
                t = [min(ms[m]["seconds"] for m in methods) for ms in nofail]
                diff = [best_at(ms["gradient"], ti) - best_at(ms[base], ti)
                        for ms, ti in zip(nofail, t, strict=True)]
            wins = sum(d >= 0 for d in diff)
            med, lo, hi = _paired_bootstrap(diff)
            lines.append(f"* no failure found by any method ({len(nofail)} cases), {view}: "
                         f"gradient >= {base} on {wins} of {len(nofail)}; median difference in "
                         f"worst badness {med:+.3g}, paired bootstrap 95 % interval "
                         f"[{lo:+.3g}, {hi:+.3g}] (target: >= 8 of 10, interval excluding 0)")
    rare = []
    for (g, s, _), ms in cases.items():
        pr = prob.get((g, s))
        found = any(ms[m]["failed"] for m in methods)
        if found and pr is not None and pr["fraction"] < RARE:
            rare.append(ms)
    if not rare:
        lines.append(f"* no case with a rare failing plant (probe fraction < {RARE:g} and some "
                     "method finding one): the second target cannot be judged here")
        return lines
    for base in [m for m in methods if m != "gradient"]:
        ratio = [(ms[base]["first_failure"] or budget)
                 / (ms["gradient"]["first_failure"] or budget) for ms in rare]
        sec = [(ms[base]["first_failure_seconds"] or ms[base]["seconds"])
               / (ms["gradient"]["first_failure_seconds"] or ms["gradient"]["seconds"])
               for ms in rare]
        censored = sum(ms[base]["first_failure"] is None
                       or ms["gradient"]["first_failure"] is None for ms in rare)
        lines.append(f"* rare failures ({len(rare)} cases): to the first failure, {base} / "
                     f"gradient, median {np.median(ratio):.3g} in evaluations, "
                     f"{np.median(sec):.3g} in seconds ({censored} cases with a method that "
                     f"found none, counted at its budget / its search time) (target: >= 2)")
    return lines


if __name__ == "__main__":
    sys.exit(main())
