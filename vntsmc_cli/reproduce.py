"""``vntsmc reproduce``: the paper's four controllers on its 2-DOF arm, with a report; the
arguments of the job :mod:`vntsmc_cli.jobs.reproduce`, parsed into its
:class:`~vntsmc_cli.jobs.specs.ReproduceSpec` (whose defaults they show)."""

from __future__ import annotations

import argparse

from .jobs.specs import ReproduceSpec

D = ReproduceSpec()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=D.out, help="output directory")
    p.add_argument("--horizon", type=float, default=D.horizon,
                   help=f"simulated seconds (default {D.horizon:g})")
    p.add_argument("--gains", action="append", default=[], metavar="FILE",
                   help="also simulate gains from a JSON file (e.g. tuned_gains.json), constant "
                        "or scheduled; repeatable")
    p.add_argument("--no-variants", action="store_true",
                   help="skip the equation-option and ς variants section")


def spec(args) -> ReproduceSpec:
    """The job's spec from the parsed flags."""
    return ReproduceSpec(out=args.out, horizon=args.horizon, gains=tuple(args.gains),
                         variants=not args.no_variants)


def run(args) -> int:
    from .jobs.reproduce import reproduce_job

    reproduce_job(spec(args))
    return 0
