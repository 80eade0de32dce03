"""``vntsmc tune``: autodiff gain tuning over uncertainty realizations (logic in ``tuning``)."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="tuning config (JSON or TOML)")
    p.add_argument("--controller", choices=("avntsmc", "ntsmc"), default="avntsmc")
    p.add_argument("--init", default="paper", help="'paper' or a gains JSON file")
    p.add_argument("--train", type=int, default=16, help="training realizations")
    p.add_argument("--validate", type=int, default=64, help="validation realizations")
    p.add_argument("--steps", type=int, default=40, help="gradient iterations (at most)")
    p.add_argument("--budget-seconds", type=float, default=200.0,
                   help="tuning budget [s]: a third for the gradient stage (ς widening + "
                        "gradient descent), then random search from the widened gains for the "
                        "gradient's time (fair baseline) and from the initial gains for the "
                        "whole stage's time (paper-start baseline); default 200; validation "
                        "and figures add ~30-60 s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="results/tune")
    p.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.json")
    p.add_argument("--plant", default="arm",
                   help="registered scenario (default: arm); horizons and settle time follow "
                        "it (arm: 2 s train, 4 s validation, 0.5 s settle; others: half the "
                        "scenario horizon, settle a tenth of it)")


def run(args) -> int:
    from tuning.run import run_tuning

    s = run_tuning(config=args.config, controller=args.controller, init=args.init,
                   train=args.train, validate=args.validate, steps=args.steps,
                   budget_seconds=args.budget_seconds, seed=args.seed, out=args.out,
                   resume=args.resume, plant=args.plant)
    return 130 if s.get("interrupted") else 0
