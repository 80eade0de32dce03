"""``vntsmc tune --robust`` and the final attack of every ``vntsmc tune``: the job's side.

The counterexample loop itself is :mod:`tuning.robust` (it prints nothing); this module
checks the job's robust options, runs one stage through the loop, runs the short attack on
the gains a job ships (:func:`tuning.robust.final_attack`, its own budget of
``final_attack_evals`` evaluations at the stress scale, not charged to the search), and
writes their sections of ``report.md`` and their progress lines.
"""

from __future__ import annotations

import math
from pathlib import Path

from .specs import flag

__all__ = ["FINAL_ATTACK_SEED_STEP", "check", "final_check", "options", "report_section",
           "run_stage", "say_lines"]

#: The final attack's seed is the job's seed plus this (another seed than the loop's).
FINAL_ATTACK_SEED_STEP = 104729


def check(spec) -> None:
    """Refuse robust options out of range, or combined with what the loop does not do,
    before any work (``ValueError`` naming the flag)."""
    fe = spec.final_attack_evals
    if not (isinstance(fe, int | float) and math.isfinite(fe) and (fe == 0 or fe >= 1)):
        raise ValueError(f"{flag('final_attack_evals')} must be 0 (off) or a finite number "
                         f">= 1, got {fe!r}")
    from tuning.attack import METHODS

    for name in ("final_attack_method", "robust_attack_method"):
        if getattr(spec, name) not in METHODS:
            raise ValueError(f"{flag(name)} must be one of {', '.join(METHODS)}, "
                             f"got {getattr(spec, name)!r}")
    if not spec.robust:
        return
    if spec.budget_seconds is not None:
        raise ValueError("--robust needs an evaluation budget (--budget-evals): its rounds "
                         "and attacks share it in evaluation units")
    if spec.resume:
        raise ValueError("--robust does not resume (its rounds are not checkpointed)")
    if spec.distributed:
        raise ValueError("--robust runs on one process (no --distributed)")
    options(spec).check()


def options(spec):
    """The :class:`~tuning.robust.RobustOptions` of a spec."""
    from tuning.robust import RobustOptions

    scale = spec.stress_factor if spec.robust_scale is None else spec.robust_scale
    return RobustOptions(rounds=spec.robust_rounds, plants=spec.robust_plants,
                         attack_evals=spec.robust_attack_evals, scale=scale,
                         method=spec.robust_attack_method)


def run_stage(spec, job, names, theta0, *, budget_evals, prefix, progress, log, extra):
    """One stage through the loop: ``(rows, results, record)`` of
    :func:`tuning.robust.run_robust`."""
    from tuning.robust import run_robust

    return run_robust(job, names, theta0, budget_evals=budget_evals, seed=spec.seed,
                      options=options(spec), prefix=prefix, progress=progress, log=log,
                      extra=extra)


def final_check(spec, job, gains, *, reuse: bool | None = None) -> dict | None:
    """The short attack on the shipped ``gains`` at the stress scale (None: turned off).

    ``reuse``: run the plants through the problem's validation program (default: for the
    ``random`` method, the only one whose search does not depend on the forward batch;
    ``False``: the attack's own program, as ``benchmarks/final_attack_paths.py`` compares).
    """
    if not spec.final_attack_evals:
        return None
    from tuning.robust import final_attack

    pb, sc = job["problem"], job["scenario"]
    # A random search's plants run through the problem's validation program (compiled by
    # the search, same loop and window) in its chunks: the same uniform draws in the same
    # order as the attack's own chunks of 16, and no program of its own to trace and
    # compile.  The other methods keep their own programs and populations.
    if reuse is None:
        reuse = spec.final_attack_method == "random"
    elif reuse and spec.final_attack_method != "random":
        raise ValueError("only the random final attack runs through the validation program")
    return final_attack(sc, gains, job["uncertainty"], evals=spec.final_attack_evals,
                        method=spec.final_attack_method,
                        seed=spec.seed + FINAL_ATTACK_SEED_STEP, scale=spec.stress_factor,
                        horizon=pb.eval_loop.num_steps * sc.sampling_period,
                        settle_time=float(pb.weights.settle_time),
                        forward=(lambda g, r: pb.metrics(g, r, "validate")) if reuse else None,
                        chunk=pb.chunk if reuse else None)


def _coords(p: dict) -> str:
    c = p.get("coordinates") or {}
    return ", ".join(f"{k} {v}" for k, v in c.items()) or "(every coordinate within half "\
                                                          "its range of the centre)"


def _verdict(a: dict) -> str:
    if a["failed"]:
        return "**a failing plant**" + (" (diverged)" if a["plants"][0]["diverged"]
                                        else " (lost tracking)")
    return "no failing plant"


def report_section(summary: dict) -> str:
    """The markdown of the robust rounds and the final attack (empty: neither ran)."""
    lines = []
    rob = summary.get("robust")
    if rob:
        lines += ["", "## Counterexample-guided tuning (--robust)", "",
                  "Each round searches from the incumbent on the training set, then attacks "
                  f"the incumbent over the uncertainty box at scale {rob['scale']:g} and adds "
                  "the worst plants found to the training set; after the first attack that "
                  "finds no failing plant (badness <= 0), one last round searches with the "
                  "rest of the budget on that training set and is attacked again; the loop "
                  "also ends after its rounds or when the budget ends. "
                  "Attack evaluations are charged to the search budget "
                  "(`tuning.robust.attack_units`). Badness = log(worst error after the settle "
                  "time / lost_error); > 0 fails.", ""]
        for stage, rec in rob["stages"].items():
            cr = rec.get("clean_round")
            lines += [f"### Stage {stage}: stopped on {rec['stop']} after "
                      f"{len(rec['rounds'])} round(s), {rec['units']:.0f} of "
                      f"{rec['budget_units']:.0f} units"
                      + ("" if cr is None else f"; first clean attack in round {cr}"), "",
                      "| round | training rows | search units | best method | validation | "
                      "attack worst badness | attack verdict | plants added |",
                      "| --- | --- | --- | --- | --- | --- | --- | --- |"]
            for rd in rec["rounds"]:
                a = rd.get("attack")
                lines.append(
                    f"| {rd['round']}{' (rest)' if rd.get('after_clean') else ''} | "
                    f"{rd['train_rows']} | {rd['search_units']:.0f} | "
                    f"{rd['best_method']} | {rd['validation']:.4g} | "
                    + (f"{a['worst_badness']:.3g} | {_verdict(a)} | {rd.get('added', 0)} |"
                       if a else "- | not attacked (budget) | 0 |"))
            added = [p for p in rec["plants"] if p.get("round") is not None]
            if added:
                lines += ["", "Plants added (round, badness: the coordinates farthest from "
                          "the box's centre):", ""]
                lines += [f"- round {p['round']}, badness {p['badness']:.3g}: {_coords(p)}"
                          for p in added]
            lines.append("")
    fa = summary.get("final_attack")
    if fa:
        w = fa["worst"]
        lines += ["", "## Final attack on the shipped gains", "",
                  f"`{fa['method']}` attack, {fa['evals']:.0f} evaluations at scale "
                  f"{fa['scale']:g} (the stress set's), {fa['seconds']:.1f} s: worst badness "
                  f"{fa['worst_badness']:.3g}, {_verdict(fa)}. Monte Carlo beside it: "
                  f"{_mc(summary)}.", "", f"Worst plant found: {_coords(w)}.", ""]
    return "\n".join(lines)


def _mc(summary: dict) -> str:
    r = summary["methods"][summary["best_method"]]
    c = summary["config"]
    return (f"test failed {r.get('test_failed')}/{c['test']}, stress failed "
            f"{r.get('stress_failed')}/{c['stress']}")


def say_lines(summary: dict) -> list[str]:
    """The progress lines of the robust stages and the final attack."""
    out = []
    for stage, rec in (summary.get("robust") or {}).get("stages", {}).items():
        out.append(f"robust {stage}: {len(rec['rounds'])} round(s), stopped on {rec['stop']}, "
                   f"{sum(1 for p in rec['plants'] if p.get('round') is not None)} plant(s) "
                   f"added, {rec['units']:.0f} of {rec['budget_units']:.0f} units")
    fa = summary.get("final_attack")
    if fa:
        out.append(f"final attack ({fa['method']}) at scale {fa['scale']:g} "
                   f"({fa['evals']:.0f} evaluations): "
                   f"worst badness {fa['worst_badness']:.3g}, "
                   + ("a failing plant" if fa["failed"] else "no failing plant")
                   + f"; Monte Carlo {_mc(summary)}")
    return out


def append_report(path: Path, summary: dict) -> None:
    """Append :func:`report_section` to ``report.md``."""
    text = report_section(summary)
    if text:
        with open(path, "a", encoding="utf-8") as f:
            f.write(text + "\n")
