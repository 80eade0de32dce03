"""``vntsmc study``: controllers over a batch of uncertainty realizations.

One process, or many with ``--distributed`` (``jax.distributed``): the batch is one global
array over every process's devices, process 0 writes the outputs.  Finished chunks are
checkpointed in ``OUT/checkpoint/``; ``--resume`` continues an interrupted study.
"""

from __future__ import annotations

import argparse
import json
import math

from . import join as _join


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", default="arm", help="scenario name (default: arm, the paper's)")
    p.add_argument("--config", metavar="FILE",
                   help="uncertainty description (.toml or .json); default: the scenario's "
                        "documented default model")
    p.add_argument("--controller", action="append", metavar="NAME",
                   help="a scenario controller (repeatable; default: all of them, e.g. the "
                        "paper's AVNTSMC and NTSMC1-3)")
    p.add_argument("--gains", action="append", metavar="FILE",
                   help="gains JSON file (public format, repeatable); named by its file stem")
    p.add_argument("--realizations", type=int, default=1024, metavar="N")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("--horizon", type=float, default=None, metavar="SECONDS",
                   help="simulated seconds (default: 4 for the arm, the scenario's horizon "
                        "otherwise, e.g. 30 for the spacecraft)")
    p.add_argument("--settle-time", type=float, default=None, metavar="SECONDS",
                   help="start of the settled window of the *_settled metrics (default: 1.5 "
                        "for the arm, half the horizon otherwise)")
    p.add_argument("--tolerance", type=float, default=0.01,
                   help="error band of the settle time (default 0.01)")
    p.add_argument("--chunk", type=int, default=256, metavar="B",
                   help="realizations per compiled call and per checkpointed chunk "
                        "(default 256; padded to a multiple of the device count)")
    p.add_argument("--bands", type=int, default=128, metavar="S",
                   help="realizations whose trajectories give the percentile-band figures "
                        "(default 128; 0: no band figures)")
    p.add_argument("--out", default="results/study", metavar="DIR")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted study checkpointed in OUT/checkpoint (same "
                        "options; the number of processes may differ); starts afresh if none")
    p.add_argument("--host-devices", type=int, default=None, metavar="N",
                   help="on a CPU host, split the CPU into N XLA devices so the batch runs on "
                        "N cores (default: the number of cores for a single-process study, 1 "
                        "per process with --distributed; a value in XLA_FLAGS wins)")
    _join.add_arguments(p)


def check_numbers(args) -> None:
    """Refuse (``ValueError`` naming the option) a horizon, settle time or tolerance that is
    not a finite number in its range, before anything starts."""
    finite = {"--horizon": (args.horizon, "> 0"), "--settle-time": (args.settle_time, ">= 0"),
              "--tolerance": (args.tolerance, "> 0")}
    for option, (value, rng) in finite.items():
        if value is None:
            continue
        ok = math.isfinite(value) and (value > 0 if rng == "> 0" else value >= 0)
        if not ok:
            raise ValueError(f"{option} must be a finite number {rng}, got {value:g}")
    if args.realizations < 1:
        raise ValueError("--realizations must be >= 1")
    if args.chunk < 1:
        raise ValueError("--chunk must be >= 1")


def run(args) -> int:
    check_numbers(args)
    if args.host_devices is not None and args.host_devices < 1:
        raise ValueError("--host-devices must be >= 1")
    _join.check_arguments(args)
    from .bench import use_host_devices

    if not args.distributed:
        # One XLA CPU device runs the scan on one core; the sharded batch uses them all.
        use_host_devices(args.host_devices)
        return _study(args, "")
    if args.host_devices is not None:
        use_host_devices(args.host_devices)
    return _join.run_joined(args, lambda label: _study(args, label), "study")


def _study(args, label: str) -> int:
    from pathlib import Path

    import jax

    import vntsmc_jax as vj

    from .jobs.study import run_study, save_study

    sc = vj.get_scenario(args.plant)
    horizon, settle = sc.study_defaults()
    if args.horizon is None:
        args.horizon = horizon
    if round(args.horizon / sc.sampling_period) < 1:
        raise ValueError(f"--horizon must be at least one sampling period of {args.plant} "
                         f"({sc.sampling_period:g} s), got {args.horizon:g}")
    if args.settle_time is None:
        args.settle_time = settle if args.horizon == horizon else args.horizon / 2
    unc = (vj.load_uncertainty(args.config, sc) if args.config else vj.default_uncertainty(sc))
    controllers = {}
    for name in args.controller or ([] if args.gains else list(sc.gains)):
        controllers[name] = sc.resolve_gains(name)
    for path in args.gains or []:
        controllers[Path(path).stem] = vj.load_gains(path, n=sc.plant.n)

    def say(line: str) -> None:
        print(f"{label}{line}", flush=True)

    say(f"study: {args.plant}, {args.realizations} realizations x {len(controllers)} "
        f"controllers, {args.horizon:g} s, seed {args.seed}, {jax.device_count()} device(s) on "
        f"{jax.process_count()} process(es)"
        + ("" if jax.process_index() == 0 else "; process 0 writes the outputs"))
    res = run_study(sc, controllers, unc, num=args.realizations, seed=args.seed,
                    horizon=args.horizon,
                    config=vj.MetricsConfig(args.settle_time, args.tolerance),
                    chunk=args.chunk, band_subset=args.bands, progress=say,
                    checkpoint=args.out, resume=args.resume)
    if res is None:  # not process 0
        say("done")
        return 0
    paths = save_study(res, args.out)
    from .jobs.study_store import StudyStore

    StudyStore(args.out).remove()
    say(f"wall time {res.wall_time:.1f} s")
    for name, s in res.summary.items():
        med = s["metrics"]["rms_error_settled"]["median"]
        failed = (f"failed {s['failed_fraction']:6.1%} (diverged {s['diverged_fraction']:.1%}, "
                  f"lost tracking {s['lost_fraction']:.1%})" if "failed" in s
                  else f"diverged {s['diverged_fraction']:6.1%}")
        say(f"  {name:10s} {failed}  median RMS error after settle "
            f"{json.dumps([round(v, 4) for v in med]) if med else 'n/a'}")
    for p in paths:
        say(f"wrote {p}")
    return 0
