"""The shipped controller's targets on the validation set, under the default objective.

A screen of an objective or a horizon (``vntsmc tune --config ...``) cannot be decided on
its own validation objective: the weights or the horizon it changes are in that number.
This rescores each run's ``tuned_gains.json`` on the run's validation set (the same seed
and sizes, so the same realizations) with the default objective and horizons, and counts
the controller targets met there, the set the decision may use (the test and stress sets
are read afterwards, never for the decision):

* tracking MSE ≤ 1e-3 rad² on every joint (after the settle time, the validation horizon);
* torque variation ≤ 300 N·m/s on every joint;
* tracking after the training horizon within 1.2× of before (``tuning.run.horizon_check``);
* no failed realization (diverged or lost tracking).

    python benchmarks/validation_targets.py RUN [RUN ...] [--json OUT.json]

``RUN``: a ``vntsmc tune`` output folder (``summary.json``, ``tuned_gains.json``).  Prints
a markdown table, one row per run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

TARGETS = {"mse": 1e-3, "tv": 300.0, "ratio": 1.2}


def _schedule(cfg: dict) -> dict | None:
    s = cfg.get("schedule")
    if not s or cfg.get("form") == "constant":
        return None
    return {"knots": len(s["knots"]), "variable": s["variable"], "fields": tuple(s["fields"]),
            "span": float(s["knots"][-1])}


def run_job(run: Path) -> tuple[dict, dict, object]:
    """``(summary, job, gains)`` of a finished ``vntsmc tune`` run ``run``: its summary, its
    job rebuilt by :func:`tuning.run.setup` from the summary's config (the same seed, sizes
    and schedule: the same realizations; the default objective and horizons) and its
    shipped gains.  Raises ValueError if the gains' form does not match the summary."""
    from tuning.run import setup
    from vntsmc_jax import is_scheduled, load_gains

    summary = json.loads((run / "summary.json").read_text())
    cfg = summary["config"]
    sched = _schedule(cfg) if summary.get("best_form", "schedule") == "schedule" else None
    job = setup(controller=cfg["controller"], train=cfg["train"], validate=cfg["validate"],
                test=cfg["test"], stress=cfg["stress"], seed=cfg["seed"], plant=cfg["plant"],
                stress_factor=cfg["stress_factor"], schedule=sched)
    gains = load_gains(run / summary.get("best_gains_file", "tuned_gains.json"),
                       n=job["scenario"].plant.n)
    if is_scheduled(gains) != (sched is not None):
        raise ValueError(f"{run}: the tuned gains' form does not match its summary")
    return summary, job, gains


def rescore(run: Path) -> dict:
    """The targets of ``run``'s tuned gains on its validation set (module docs)."""
    from tuning.run import horizon_check, score

    summary, job, gains = run_job(run)
    cfg = summary["config"]
    row = score(job["problem"], gains, job["splits"], sets=("validate",))["validate"]
    check = horizon_check(job, gains, "validate")
    ratio = check.get("ratio")
    met = {"mse": max(row["mse"]) <= TARGETS["mse"], "tv": max(row["tv"]) <= TARGETS["tv"],
           "ratio": ratio is not None and max(ratio) <= TARGETS["ratio"],
           "failed": row["failed"] == 0}
    return {"run": str(run), "seed": cfg["seed"], "objective": row["objective"],
            "failed": row["failed"], "mse": row["mse"], "tv": row["tv"], "ratio": ratio,
            "met": met, "cells": sum(met.values())}


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]" if v is not None else "–"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()  # float64, as ``vntsmc tune`` runs
    rows = [rescore(r) for r in a.runs]
    print("| run | seed | validation objective (default weights) | failed | MSE [rad²] | "
          "TV [N·m/s] | late / early | targets met |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['run']} | {r['seed']} | {r['objective']:.4g} | {r['failed']} | "
              f"{_fmt(r['mse'])} | {_fmt(r['tv'])} | {_fmt(r['ratio'])} | {r['cells']} / 4 |")
    print(f"\ntargets met in all: {sum(r['cells'] for r in rows)} of {4 * len(rows)}")
    if a.json is not None:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
