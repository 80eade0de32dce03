"""``vntsmc study``: controllers over a batch of uncertainty realizations."""

from __future__ import annotations

import argparse
import json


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
    p.add_argument("--out", default="results/study", metavar="DIR")


def run(args) -> int:
    from pathlib import Path

    import jax

    import vntsmc_jax as vj
    from vntsmc_jax._study import run_study, save_study

    if args.realizations < 1:
        raise ValueError("--realizations must be >= 1")
    sc = vj.get_scenario(args.plant)
    horizon, settle = sc.study_defaults()
    if args.horizon is None:
        args.horizon = horizon
    if args.settle_time is None:
        args.settle_time = settle if args.horizon == horizon else args.horizon / 2
    unc = (vj.load_uncertainty(args.config, sc) if args.config else vj.default_uncertainty(sc))
    controllers = {}
    for name in args.controller or ([] if args.gains else list(sc.gains)):
        controllers[name] = sc.resolve_gains(name)
    for path in args.gains or []:
        controllers[Path(path).stem] = vj.load_gains(path, n=sc.plant.n)
    print(f"study: {args.plant}, {args.realizations} realizations x {len(controllers)} "
          f"controllers, {args.horizon:g} s, seed {args.seed}, {len(jax.devices())} device(s)",
          flush=True)
    res = run_study(sc, controllers, unc, num=args.realizations, seed=args.seed,
                    horizon=args.horizon,
                    config=vj.MetricsConfig(args.settle_time, args.tolerance),
                    progress=lambda s: print(s, flush=True))
    paths = save_study(res, args.out)
    print(f"wall time {res.wall_time:.1f} s")
    for name, s in res.summary.items():
        med = s["metrics"]["rms_error_settled"]["median"]
        print(f"  {name:10s} diverged {s['diverged_fraction']:6.1%}  median RMS error after "
              f"settle {json.dumps([round(v, 4) for v in med]) if med else 'n/a'}")
    for p in paths:
        print(f"wrote {p}")
    return 0
