"""The job's final attack by its two paths: the attack's own program, or the validation program.

``vntsmc tune``'s final attack (``--final-attack-method random``, the default) runs its
plants through the tuning problem's validation program, which the search compiled
(``tuning.attack.Target.forward``), in that program's chunks of 64.  This replays each
run's final attack on its shipped gains both ways, by the job's own call
(``vntsmc_cli.jobs.robust_report.final_check`` with the run's seed, scale and budget):
``reuse=False``, the attack's own program (the map from ``z`` fused into the loop, in
chunks of 16), and ``reuse=True``, the validation program.  The uniform draws are the
same, in the same order; the table says whether the worst badness, the worst plant and
the first failing evaluation agree, and each path's wall time (the own program's includes
its compile; the validation program is compiled by a first call on the test set before
the clock starts, as in the job).

    python benchmarks/final_attack_paths.py RUN [RUN ...]

``RUN``: a finished ``vntsmc tune`` output folder of the arm or the spacecraft (its
``summary.json`` and tuned gains).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from validation_targets import run_job


def replay(run: Path) -> dict:
    """Both paths of ``run``'s final attack (module docs)."""
    from vntsmc_cli.jobs.robust_report import final_check
    from vntsmc_cli.jobs.specs import TuneSpec

    summary, job, gains = run_job(run)
    cfg = summary["config"]
    fa = summary.get("final_attack")
    if not fa or fa["method"] != "random":
        raise ValueError(f"{run}: no random final attack in its summary")
    # the job's own call, with the run's seed, scale and budget
    spec = TuneSpec(seed=int(cfg["seed"]), stress_factor=float(cfg["stress_factor"]),
                    final_attack_evals=float(fa["evals"]), final_attack_method="random")
    job["problem"].metrics(gains, job["splits"].test)  # compiled, as the search leaves it
    t = time.perf_counter()
    own = final_check(spec, job, gains, reuse=False)
    t_own = time.perf_counter() - t
    t = time.perf_counter()
    via = final_check(spec, job, gains, reuse=True)
    t_via = time.perf_counter() - t
    same_plant = (own["plants"][0]["z"] == via["plants"][0]["z"]) if own["plants"] else None
    return {"run": str(run), "seed": cfg["seed"], "shipped": fa["worst_badness"],
            "own": own["worst_badness"], "validation": via["worst_badness"],
            "identical": own["worst_badness"] == via["worst_badness"],
            "same_plant": same_plant,
            "first_failure": (own["attacks"][0]["first_failure"],
                              via["attacks"][0]["first_failure"]),
            "own_seconds": t_own, "validation_seconds": t_via}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    a = ap.parse_args(argv)
    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()  # float64, as ``vntsmc tune`` runs
    print("| run | seed | shipped worst badness | own program | validation program | "
          "identical | same plant | first failure (own, validation) | seconds (own, "
          "validation) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for run in a.runs:
        r = replay(run)
        print(f"| {r['run']} | {r['seed']} | {r['shipped']:.6g} | {r['own']:.17g} | "
              f"{r['validation']:.17g} | {r['identical']} | {r['same_plant']} | "
              f"{r['first_failure']} | {r['own_seconds']:.1f}, "
              f"{r['validation_seconds']:.1f} |")


if __name__ == "__main__":
    main()
