"""Robust against standard tuning, per seed: Monte Carlo failures, a fresh attack, test objective.

For each seed, runs ``vntsmc tune --seed S --out OUT/standard/seedS`` and ``vntsmc tune
--robust --seed S --out OUT/robust/seedS`` (each in a fresh process; extra ``vntsmc tune``
options after ``--`` go to every run; ``--skip-existing`` reuses a run folder that has its
``summary.json``). ``--variant NAME:FLAGS`` (repeatable) replaces the one robust run by
named ones, ``vntsmc tune --robust FLAGS`` into ``OUT/NAME/seedS`` (e.g. ``--variant robust
--variant "robust-prox:--schedule-method prox-linear"``). Then it attacks each run's
``tuned_gains.json`` afresh (kept in the run folder as ``fresh_attack.json``, reused by
``--skip-existing`` when its settings are the same): a
:func:`tuning.attack.run_attack` search (``--method``, ``--attack-evals`` evaluations,
``--attack-seed``, another seed than any the runs used) over the uncertainty box at
``--scale`` (default 1.5, the stress set's), on the validation horizon and settle time.

Tabulates per seed and run: test and stress failed counts (diverged + lost), test
objective, the fresh attack's worst badness and whether it found a failing plant; and the
issue's targets per robust variant: 0 failed, no failing plant and a lower worst badness
than the standard gains', test objective ratio robust / standard <= 1.1; with several
variants, each later one against the first: its fresh attack's worst badness and its test
objective no worse.

    python benchmarks/robust_vs_standard.py --seeds 0 1 [--out results/robust_vs_standard]
        [--attack-evals 1024] [--attack-seed 7] [--skip-existing] [--variant NAME:FLAGS ...]
        [--kinds standard,NAME,...] [-- vntsmc tune options]

Writes ``OUT/robust_vs_standard.json`` and ``OUT/robust_vs_standard.md``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's packages


def _tune(seed: int, out: Path, extra: list[str], skip: bool) -> dict:
    if not (skip and (out / "summary.json").exists()):
        cmd = [sys.executable, "-m", "vntsmc_cli", "tune", "--seed", str(seed), "--out",
               str(out), *extra]
        print("$", " ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True)
    return json.loads((out / "summary.json").read_text())


def _attack(run: Path, s: dict, a) -> dict:
    """The fresh attack on ``run``'s shipped gains, kept in ``run/fresh_attack.json`` with
    its settings; ``--skip-existing`` reuses one made with the same settings (the attack
    is deterministic: same gains, settings and seed, same result)."""
    key = {"method": a.method, "evals": a.attack_evals, "seed": a.attack_seed,
           "scale": a.scale, "config": a.config}
    path = run / "fresh_attack.json"
    if a.skip_existing and path.exists():
        kept = json.loads(path.read_text())
        if kept.get("settings") == key:
            return kept["result"]
    out = _fresh_attack(run, s, a)
    path.write_text(json.dumps({"settings": key, "result": out}, indent=1))
    return out


def _fresh_attack(run: Path, s: dict, a) -> dict:
    from tuning.attack import AttackOptions, attack_target, run_attack
    from tuning.run import default_horizons, load_config, uncertainty_of
    from vntsmc_jax import get_scenario, load_gains
    from vntsmc_jax.uncertainty import describe, uncertainty_box

    c = s["config"]
    sc = get_scenario(c["plant"])
    cfg = load_config(a.config)
    _, vh, settle = default_horizons(sc, cfg)
    gains = load_gains(run / "tuned_gains.json", n=sc.plant.n)
    box = uncertainty_box(sc, uncertainty_of(cfg, sc), scale=a.scale)
    target = attack_target(sc, gains, box, horizon=vh, settle_time=settle)
    res = run_attack(target, gains, a.method, budget_evals=a.attack_evals, seed=a.attack_seed,
                     options=AttackOptions())
    top = sorted(range(box.dim), key=lambda i: -abs(res.z[i]))[:6]
    return {"badness": res.badness, "failed": res.failed, "diverged": res.diverged,
            "evals": res.evals, "seconds": res.seconds, "first_failure": res.first_failure,
            "worst": describe(box, res.z, [box.names[i] for i in top])}


def _cell(s: dict) -> dict:
    r = s["methods"][s["best_method"]]
    rob = s.get("robust") or {}
    rounds = {k: len(v["rounds"]) for k, v in rob.get("stages", {}).items()}
    return {"best": s["best_method"], "validation": r["validation"],
            "test": r["test_objective"], "stress": r["stress_objective"],
            "test_failed": r["test_failed"], "stress_failed": r["stress_failed"],
            "wall": s["wall_seconds"], "rounds": rounds,
            "stops": {k: v["stop"] for k, v in rob.get("stages", {}).items()}}


def _variants(specs: list[str]) -> dict:
    """``NAME:FLAGS`` (FLAGS shell-split; ``NAME`` alone: none) -> ``{NAME: [flags]}``."""
    out = {}
    for v in specs:
        name, _, flags = v.partition(":")
        if not name or name == "standard" or name in out or "/" in name:
            raise SystemExit(f"--variant {v!r}: needs a new name other than standard")
        out[name] = shlex.split(flags)
    return out


def _targets(rb: dict, st: dict) -> dict:
    """The issue's targets of a robust run against the standard run of its seed."""
    return {"robust_zero_failed": rb["test_failed"] == 0 and rb["stress_failed"] == 0,
            "robust_attack_clean": not rb["attack"]["failed"],
            "robust_lower_badness": rb["attack"]["badness"] < st["attack"]["badness"],
            "test_ratio": rb["test"] / st["test"]}


def _versus(v: dict, base: dict) -> dict:
    """A variant against the first variant: fresh attack badness and test objective."""
    return {"badness_no_worse": v["attack"]["badness"] <= base["attack"]["badness"],
            "badness_difference": v["attack"]["badness"] - base["attack"]["badness"],
            "test_no_worse": v["test"] <= base["test"], "test_ratio": v["test"] / base["test"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--out", default="results/robust_vs_standard")
    p.add_argument("--scale", type=float, default=1.5)
    p.add_argument("--attack-evals", type=float, default=1024.0)
    p.add_argument("--attack-seed", type=int, default=7)
    p.add_argument("--method", default="gradient")
    p.add_argument("--config", default=None, help="the runs' tuning config, if any")
    p.add_argument("--skip-existing", action="store_true")
    p.add_argument("--variant", action="append", default=None, metavar="NAME:FLAGS",
                   help="a robust run NAME with vntsmc tune FLAGS besides --robust "
                        "(repeatable; default one, robust)")
    p.add_argument("--kinds", default=None,
                   help="which runs to make and attack (comma-separated among standard and "
                        "the variants' names; default all)")
    p.add_argument("extra", nargs=argparse.REMAINDER, help="after --: vntsmc tune options")
    a = p.parse_args(argv)
    extra = a.extra[1:] if a.extra[:1] == ["--"] else a.extra
    if a.config:
        extra = ["--config", a.config, *extra]
    variants = _variants(a.variant or ["robust"])
    runs = {"standard": [], **{k: ["--robust", *f] for k, f in variants.items()}}
    kinds = list(runs) if a.kinds is None else a.kinds.split(",")
    unknown = [k for k in kinds if k not in runs]
    if unknown:
        p.error(f"--kinds {unknown}: not among {', '.join(runs)}")
    out = Path(a.out)
    rows = []
    for seed in a.seeds:
        row = {"seed": seed}
        for kind, flags in runs.items():
            if kind not in kinds:
                continue
            run = out / kind / f"seed{seed}"
            s = _tune(seed, run, [*flags, *extra], a.skip_existing)
            row[kind] = {**_cell(s), "attack": _attack(run, s, a)}
        rows.append(row)
        print(json.dumps(row, indent=1), flush=True)
        st = row.get("standard")
        row["targets"] = {k: _targets(row[k], st) for k in variants if k in row and st}
        first = next(iter(variants))
        row["versus"] = {k: _versus(row[k], row[first]) for k in variants
                         if k != first and k in row and first in row}
    out.mkdir(parents=True, exist_ok=True)
    (out / "robust_vs_standard.json").write_text(json.dumps(
        {"args": {k: v for k, v in vars(a).items() if k != "extra"}, "extra": extra,
         "rows": rows}, indent=1))
    lines = [f"# Robust vs standard `vntsmc tune` (fresh `{a.method}` attack, "
             f"{a.attack_evals:g} evaluations at scale {a.scale:g}, seed {a.attack_seed})", "",
             "| seed | run | chosen | rounds (stop) | test | test failed | stress failed | "
             "attack worst badness | attack found a failing plant | wall [s] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for kind in runs:
            if kind not in row:
                continue
            c = row[kind]
            rs = ", ".join(f"{k} {n} ({c['stops'][k]})" for k, n in c["rounds"].items()) or "-"
            lines.append(f"| {row['seed']} | {kind} | {c['best']} | {rs} | {c['test']:.4g} | "
                         f"{c['test_failed']} | {c['stress_failed']} | "
                         f"{c['attack']['badness']:.3g} | "
                         f"{'yes' if c['attack']['failed'] else 'no'} | {c['wall']:.0f} |")
    lines += ["", "| seed | run | 0 failed | attack clean | lower badness than standard | "
              "test ratio run / standard |", "| --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for k, t in row["targets"].items():
            lines.append(f"| {row['seed']} | {k} | {t['robust_zero_failed']} | "
                         f"{t['robust_attack_clean']} | {t['robust_lower_badness']} | "
                         f"{t['test_ratio']:.3f} |")
    for k in list(variants)[1:]:
        vs = [(row["seed"], row["versus"][k]) for row in rows if k in row["versus"]]
        if not vs:
            continue
        lines += ["", f"| seed | {k} against {next(iter(variants))}: badness no worse | "
                  "badness difference | test no worse | test ratio |",
                  "| --- | --- | --- | --- | --- |"]
        lines += [f"| {sd} | {v['badness_no_worse']} | {v['badness_difference']:+.3g} | "
                  f"{v['test_no_worse']} | {v['test_ratio']:.3f} |" for sd, v in vs]
        both = sum(v["badness_no_worse"] and v["test_no_worse"] for _, v in vs)
        lines.append(f"\nBoth no worse on {both} of {len(vs)} seeds.")
    totals = {k: sum(bool(row["targets"][k]["robust_lower_badness"]
                          and row["targets"][k]["robust_attack_clean"])
                     for row in rows if k in row["targets"]) for k in variants}
    lines += [""] + [f"{k}: attack clean and lower badness than standard on {n} of "
                     f"{m} seeds." for k, n in totals.items()
                     if (m := sum(k in row["targets"] for row in rows))]
    (out / "robust_vs_standard.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
