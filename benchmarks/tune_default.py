"""What the default ``vntsmc tune`` buys, over several seeds: constant gains, schedule, both.

Runs ``vntsmc tune --seed S --out OUT/seedS`` (its defaults: ``--form both``, the
evaluation budget) for each seed in a fresh process, then tabulates, per seed, the
constant stage's best gains, the schedule stage's best gains and the portfolio's choice
(the lower validation objective) on the test and stress sets: objective, failed runs
(diverged + lost), tracking MSE and torque TV per joint, the tracking ratio after / before
the training horizon, and the run's wall time and peak memory.  ``--repeat`` runs seed 0
a second time and checks that ``tuned_gains.json`` is byte-identical.

    python benchmarks/tune_default.py --seeds 5 [--repeat] [--out results/tune_default]
        [--overwrite | --reuse] [-- extra vntsmc tune options]

A seed whose folder holds a finished run is refused by ``vntsmc tune`` (nothing is
replaced); ``--overwrite`` passes ``--overwrite`` to every run; ``--reuse`` reads a seed's
finished run (the same command and code give the same run) instead of running it again.

Writes ``OUT/tune_default.json`` and ``OUT/tune_default.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np


def _run(seed: int, out: Path, extra: list[str], reuse: bool = False) -> dict:
    if reuse and (out / "summary.json").exists():
        print(f"reusing the finished run in {out}", flush=True)
        return json.loads((out / "summary.json").read_text())
    cmd = [sys.executable, "-m", "vntsmc_cli", "tune", "--seed", str(seed), "--out", str(out),
           *extra]
    print("$", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)
    return json.loads((out / "summary.json").read_text())


def _stage_best(s: dict, stage: str) -> str | None:
    rows = {k: r for k, r in s["methods"].items()
            if k.startswith(f"{stage}:") or (s["config"]["form"] == stage)}
    if not rows:
        return None
    return min(rows, key=lambda k: rows[k]["validation"]
               if rows[k]["validation"] is not None else np.inf)


def _cell(r: dict) -> dict:
    t = r["test_metrics"]
    return {"method": r["method"], "validation": r["validation"],
            "test": r["test_objective"], "stress": r["stress_objective"],
            "test_failed": r.get("test_failed", r["test_diverged"]),
            "stress_failed": r.get("stress_failed", r["stress_diverged"]),
            "test_mse": t["mse"], "test_tv": t["tv"]}


def _schedule_steps(path: Path) -> dict | None:
    """The largest factor between adjacent knots per scheduled gain and the roughness
    ``Σ (w_{k+1} − w_k)²`` of a gains file's schedule (``None``: constant gains)."""
    sched = json.loads(path.read_text()).get("schedule")
    if not sched:
        return None
    d = {k: np.diff(np.asarray(w, dtype=float), axis=0) for k, w in sched["weights"].items()}
    return {"factor": {k: float(np.exp(np.abs(v).max())) if v.size else 1.0
                       for k, v in sorted(d.items())},
            "roughness": float(sum(np.sum(v ** 2) for v in d.values()))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--repeat", action="store_true", help="rerun seed 0, compare the gains")
    p.add_argument("--out", default="results/tune_default")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the finished runs in OUT/seedS (vntsmc tune --overwrite)")
    p.add_argument("--reuse", action="store_true",
                   help="read a seed's finished run (OUT/seedS/summary.json) instead of "
                        "running it again (the same command and code give the same run)")
    p.add_argument("extra", nargs=argparse.REMAINDER, help="after --: vntsmc tune options")
    a = p.parse_args(argv)
    extra = [x for x in a.extra if x != "--"]
    options = extra + (["--overwrite"] if a.overwrite else [])
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    per = []
    for seed in range(a.seeds):
        s = _run(seed, out / f"seed{seed}", options, a.reuse)
        row = {"seed": seed, "wall_seconds": s["wall_seconds"], "peak_rss_mb": s["peak_rss_mb"],
               "best_method": s["best_method"], "best_form": s.get("best_form"),
               "horizon_check": s.get("horizon_check"), "final_attack": s.get("final_attack")}
        for stage in ("constant", "schedule"):
            k = _stage_best(s, stage)
            row[stage] = None if k is None else _cell(s["methods"][k])
        row["chosen"] = _cell(s["methods"][s["best_method"]])
        per.append(row)
    result = {"seeds": a.seeds, "extra": extra, "runs": per}
    if a.repeat:
        again = out / "seed0_repeat"
        _run(0, again, options)
        same = ((out / "seed0" / "tuned_gains.json").read_bytes()
                == (again / "tuned_gains.json").read_bytes())
        result["repeat_identical"] = same
        print("seed 0 twice: tuned_gains.json", "identical" if same else "DIFFERENT")
    (out / "tune_default.json").write_text(json.dumps(result, indent=1))
    lines = ["| seed | constant validation | schedule validation | constant test (stress) | "
             "schedule test (stress) | chosen | "
             "chosen failed test / stress | chosen test MSE [rad²] | chosen test TV "
             "[N·m/s] | after / before T_train | final attack: worst badness (failed) | wall [s] | "
             "peak [MB] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    f = lambda v: "[" + ", ".join(f"{x:.3g}" for x in v) + "]"  # noqa: E731
    for r in per:
        c, sch, ch = r["constant"], r["schedule"], r["chosen"]
        hc = r["horizon_check"] or {}
        fa = r["final_attack"]
        attack = (f"{fa['worst_badness']:.3g} ({'yes' if fa['failed'] else 'no'})" if fa
                  else "-")
        lines.append(
            f"| {r['seed']} | {c['validation']:.4g} | "
            + (f"{sch['validation']:.4g}" if sch else "-")
            + f" | {c['test']:.3g} ({c['stress']:.3g}) | "
            + (f"{sch['test']:.3g} ({sch['stress']:.3g})" if sch else "-")
            + f" | {r['best_method']} | {ch['test_failed']} / {ch['stress_failed']} | "
            f"{f(ch['test_mse'])} | {f(ch['test_tv'])} | "
            f"{f(hc['ratio']) if hc.get('ratio') else '-'} | {attack} | "
            f"{r['wall_seconds']:.0f} | "
            f"{r['peak_rss_mb']:.0f} |")
    for key in ("constant", "schedule", "chosen"):
        vals = [r[key] for r in per if r[key]]
        if vals:
            lines.append(f"\n{key}: median validation "
                         f"{np.median([v['validation'] for v in vals]):.4g}, "
                         f"median test {np.median([v['test'] for v in vals]):.3g}, "
                         f"median stress {np.median([v['stress'] for v in vals]):.3g}, "
                         f"failed test {sum(v['test_failed'] for v in vals)}, "
                         f"stress {sum(v['stress_failed'] for v in vals)}")
    steps = [(r["seed"], _schedule_steps(out / f"seed{r['seed']}" / "tuned_gains.json"))
             for r in per]
    steps = [(seed, st) for seed, st in steps if st]
    if steps:
        names = list(steps[0][1]["factor"])
        lines += ["\nchosen schedules: the largest factor between adjacent knots per gain, "
                  "exp(max |w_{k+1} - w_k|), and the roughness sum (w_{k+1} - w_k)^2\n",
                  "| seed | " + " | ".join(names) + " | roughness |",
                  "| --- |" + " --- |" * (len(names) + 1)]
        for seed, st in steps:
            lines.append(f"| {seed} | " + " | ".join(f"{st['factor'][k]:.3g}" for k in names)
                         + f" | {st['roughness']:.3g} |")
    if "repeat_identical" in result:
        lines.append(f"\nseed 0 run twice: tuned_gains.json "
                     f"{'identical' if result['repeat_identical'] else 'different'}")
    (out / "tune_default.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
