"""``vntsmc tune``: the arguments of the job :mod:`vntsmc_cli.jobs.tune`, parsed into its
:class:`~vntsmc_cli.jobs.specs.TuneSpec` (whose defaults they show); the job module is
imported when the subcommand runs."""

from __future__ import annotations

import argparse

from . import join as _join
from .jobs.specs import DEFAULT_BUDGET_EVALS, FORMS, GRAD_COST, TuneSpec

D = TuneSpec()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=D.config, help="tuning config (JSON or TOML)")
    p.add_argument("--controller", choices=("avntsmc", "ntsmc"), default=D.controller)
    p.add_argument("--init", default=D.init,
                   help="'paper' (the scenario's default preset of that controller) or a "
                        "gains JSON file")
    p.add_argument("--method", default=D.method,
                   help="auto (default: the methods the comparison found best, see "
                        "docs/tuning.md), or one or more of random, cmaes, sep-cmaes, gradient, "
                        "smoothed, alpha, ivw, hybrid, hybrid-lbfgs, random-hybrid, guided, "
                        "prox-linear, prox-hybrid "
                        "(comma-separated)")
    p.add_argument("--schedule-method", default=D.schedule_method, metavar="M",
                   help="the schedule stage's methods instead (same names; default: as "
                        "--method), e.g. --schedule-method prox-linear keeps --method auto's "
                        "random search on the constant stage")
    p.add_argument("--train", type=int, default=D.train,
                   help=f"training realizations (default {D.train})")
    p.add_argument("--validate", type=int, default=D.validate, help="validation realizations")
    p.add_argument("--test", type=int, default=D.test, help="test realizations (reported only)")
    p.add_argument("--stress", type=int, default=D.stress,
                   help="stress realizations: every spread inflated by --stress-factor")
    p.add_argument("--stress-factor", type=float, default=D.stress_factor,
                   help=f"stress spread factor (default {D.stress_factor:g})")
    p.add_argument("--train-scale", type=float, default=D.train_scale, metavar="F",
                   help="draw the training realizations with every spread times F (the "
                        f"same draws pushed outward; default {D.train_scale:g}); validation, "
                        "test and stress sets are unchanged")
    p.add_argument("--form", choices=FORMS, default=D.form,
                   help="what to tune: constant gains, a gain schedule, or both (constant "
                        "gains, then a schedule from them; the lower validation objective is "
                        "kept, the constant gains are written too). Default: both, or "
                        "schedule when --schedule K is given")
    p.add_argument("--budget-evals", type=budget_evals, default=D.budget_evals, metavar="N",
                   help="search budget in evaluations (rollouts of the training batch; a "
                        f"candidate with its gradient counts as {GRAD_COST:g}), shared by the "
                        "stages and methods: the same command and seed give the same "
                        "tuned_gains.json on any machine and load. Default "
                        f"{DEFAULT_BUDGET_EVALS} (unless --budget-seconds)")
    p.add_argument("--budget-seconds", type=float, default=D.budget_seconds, metavar="S",
                   help="search budget in wall-clock seconds instead (for equal-time "
                        "comparisons; the result then depends on the machine's speed and load)")
    p.add_argument("--constant-share", type=float, default=D.constant_share, metavar="F",
                   help="share of the budget of the constant stage of --form both (default "
                        f"{D.constant_share:g}; the schedule stage gets the rest)")
    p.add_argument("--seed", type=int, default=D.seed)
    p.add_argument("--out", default=D.out)
    p.add_argument("--resume", action="store_true",
                   help="continue an unfinished run from DIR/checkpoint_<method>.json")
    add_overwrite_argument(p, "run")
    p.add_argument("--plant", default=D.plant,
                   help="registered scenario (default: arm); horizons and settle time follow "
                        "it (arm: 2 s train, 4 s validation, 0.5 s settle)")
    add_schedule_arguments(p)
    add_robust_arguments(p)
    _join.add_arguments(p)


def budget_evals(text: str) -> int:
    """``--budget-evals N``: a whole number of evaluations >= 1 (argparse type)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"needs a whole number of evaluations >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"needs a whole number of evaluations >= 1, got {n}")
    return n


def add_overwrite_argument(p: argparse.ArgumentParser, what: str) -> None:
    """``--overwrite``: write into a folder that holds a finished ``what`` (tune, study,
    tune-compare); without it such a folder is refused before any work."""
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace the finished {what} in --out (without it, a folder that "
                        f"holds one is refused before any work, exit status 2)")


def add_robust_arguments(p: argparse.ArgumentParser) -> None:
    """``--robust`` and its settings, ``--final-attack-evals``."""
    p.add_argument("--robust", action="store_true",
                   help="counterexample-guided tuning: rounds of search, each followed by an "
                        "attack on the incumbent whose worst plants join the training set; "
                        "after the first attack that finds no failing plant, one last round "
                        "searches with the rest of the budget and is attacked again (attack "
                        "evaluations are charged to --budget-evals)")
    p.add_argument("--robust-rounds", type=int, default=D.robust_rounds, metavar="R",
                   help=f"at most R rounds per stage (default {D.robust_rounds})")
    p.add_argument("--robust-plants", type=int, default=D.robust_plants, metavar="P",
                   help=f"attacks, i.e. worst plants added, per round (default "
                        f"{D.robust_plants})")
    p.add_argument("--robust-attack-evals", type=float, default=D.robust_attack_evals,
                   metavar="N", help="attack evaluations per round (rollouts of one "
                                     f"realization; default {D.robust_attack_evals:g})")
    p.add_argument("--robust-scale", type=float, default=D.robust_scale, metavar="S",
                   help="scale of the attacked uncertainty box (default: --stress-factor)")
    p.add_argument("--robust-attack-method", default=D.robust_attack_method,
                   choices=("gradient", "random", "cmaes"),
                   help="the rounds' attack on the incumbent (default %(default)s: the "
                        "projected gradient ascent from a screening sample, docs/verify.md)")
    p.add_argument("--final-attack-evals", type=float, default=D.final_attack_evals,
                   metavar="N", help="evaluations of the attack on the shipped gains at the "
                                     f"stress scale (default {D.final_attack_evals:g}; 0: off)")
    p.add_argument("--final-attack-method", default=D.final_attack_method,
                   choices=("gradient", "random", "cmaes"),
                   help="the final attack's search (default %(default)s: on the tuned "
                        "gains' stress box it found failing plants as often as the gradient "
                        "ascent and CMA-ES, at the lowest cost, docs/verify.md)")


def _knot_count(text: str) -> int:
    k = int(text)
    if k < 1:
        raise argparse.ArgumentTypeError(f"needs K >= 1 knots, got {k}")
    return k


def add_schedule_arguments(p: argparse.ArgumentParser, compare: bool = False) -> None:
    """``--schedule K``, ``--schedule-on``, ``--schedule-gains`` (tune and tune-compare;
    ``compare``: ``--schedule-on time,error`` compares both variables)."""
    p.add_argument("--schedule", type=_knot_count, default=None, metavar="K",
                   help="tune a gain schedule on K knots (time: spread over --schedule-span; "
                        "error: over the normalised error 0..1) instead of constant gains; "
                        "the weights start at 0, i.e. at the constant start")
    p.add_argument("--schedule-on", default="time",
                   choices=("time", "error", "time,error") if compare else ("time", "error"),
                   help="scheduling variable (default: time)"
                        + ("; time,error runs every method on both" if compare else ""))
    p.add_argument("--schedule-span", type=float, default=None, metavar="S",
                   help="time knots spread over [0, S] s (default: the settle time, the "
                        "transient, so the constant tail after the last knot is trained "
                        "over the whole tracking window)")
    p.add_argument("--schedule-gains", default=None, metavar="G1,G2,...",
                   help="gains to schedule (default: every schedulable gain of the controller: "
                        "lam,varsigma,d1,d2,d3 for avntsmc, lam,varsigma,b1,b2,b3 for ntsmc)")


def schedule_option(args) -> dict | None:
    """The ``schedule`` of a job spec (:func:`tuning.run.setup`) from the parsed flags."""
    span = getattr(args, "schedule_span", None)
    if args.schedule is None:
        if args.schedule_gains is not None or args.schedule_on != "time" or span is not None:
            raise ValueError("--schedule-on, --schedule-span and --schedule-gains need "
                             "--schedule K")
        return None
    if span is not None and "time" not in args.schedule_on:
        raise ValueError("--schedule-span applies to --schedule-on time only")
    fields = None
    if args.schedule_gains is not None:
        fields = tuple(f.strip() for f in args.schedule_gains.split(",") if f.strip())
        if not fields:
            raise ValueError("--schedule-gains names no gain")
    out = {"knots": args.schedule, "variable": args.schedule_on, "fields": fields}
    if span is not None:
        out["span"] = span
    return out


def spec(args) -> TuneSpec:
    """The job's spec from the parsed flags."""
    return TuneSpec(config=args.config, controller=args.controller, init=args.init,
                    train=args.train, validate=args.validate, test=args.test,
                    stress=args.stress, stress_factor=args.stress_factor, method=args.method,
                    train_scale=args.train_scale,
                    schedule_method=args.schedule_method,
                    budget_evals=args.budget_evals, budget_seconds=args.budget_seconds,
                    constant_share=args.constant_share, seed=args.seed, out=args.out,
                    resume=args.resume, plant=args.plant,
                    schedule=schedule_option(args), form=args.form,
                    distributed=args.distributed, overwrite=args.overwrite,
                    robust=args.robust,
                    robust_rounds=args.robust_rounds, robust_plants=args.robust_plants,
                    robust_attack_evals=args.robust_attack_evals,
                    robust_scale=args.robust_scale,
                    robust_attack_method=args.robust_attack_method,
                    final_attack_evals=args.final_attack_evals,
                    final_attack_method=args.final_attack_method)


def run(args) -> int:
    _join.check_arguments(args)
    s = spec(args)
    s.check()
    from .jobs.outdir import refuse_finished
    from .jobs.specs import TUNE_FINISHED

    # before joining a distributed run: no process waits for peers to be refused
    refuse_finished(s.out, markers=TUNE_FINISHED, command="vntsmc tune",
                    overwrite=s.overwrite)
    if not args.distributed:
        # One XLA CPU device per core: a query's candidates are spread over them.
        from ._jax_setup import use_host_devices

        use_host_devices()
        return _tune(args, "")
    return _join.run_joined(args, lambda label: _tune(args, label), "tune")


def _tune(args, label: str) -> int:
    import jax

    from .jobs.tune import run_tuning

    if args.distributed:
        print(f"{label}tuning on {jax.device_count()} device(s) of {jax.process_count()} "
              "process(es)" + ("" if jax.process_index() == 0 else
                               "; process 0 shows progress and writes the outputs"), flush=True)
    s = run_tuning(spec(args))
    if args.distributed and jax.process_index() != 0:
        print(f"{label}done", flush=True)
    return 130 if s.get("interrupted") else 0
