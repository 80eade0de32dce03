"""The jobs' specs: every option of ``vntsmc tune``, ``tune-compare``, ``study``,
``reproduce``, ``bench`` and ``verify`` with its default, each once.

The command line builds its flags from these fields (``budget_evals`` is
``--budget-evals``, :func:`flag`), notebooks and config files fill them in, and the jobs
(:mod:`vntsmc_cli.jobs.tune`, :mod:`~vntsmc_cli.jobs.compare`,
:mod:`~vntsmc_cli.jobs.study`, :mod:`~vntsmc_cli.jobs.reproduce`,
:mod:`~vntsmc_cli.jobs.bench`) run them.  This module imports no JAX, so ``vntsmc --help``
stays fast.

>>> StudySpec(realizations=0).check()
Traceback (most recent call last):
...
ValueError: --realizations must be >= 1
>>> BenchSpec().batch, ReproduceSpec().horizon
((1, 64, 1024), 6.0)
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

from tuning.defaults import GRAD_COST, SPLIT_SIZES, STRESS_FACTOR

__all__ = ["COMPARE_FINISHED", "CONSTANT_SHARE", "DEFAULT_BUDGET_EVALS",
           "DEFAULT_COMPARE_BUDGET", "DEFAULT_COMPARE_METHODS", "DEFAULT_FORM",
           "DEFAULT_SCHEDULE", "DEFAULT_VERIFY_BUDGET", "EXPORT_FORMATS", "FORMS", "GRAD_COST",
           "SCHEDULE_COMPARE_METHODS", "STUDY_FINISHED", "TUNE_FINISHED", "TUNE_TRAIN",
           "VERIFY_METHODS",
           "BenchSpec", "CompareSpec", "ExportSpec", "ReproduceSpec", "StudySpec", "TuneSpec",
           "VerifySpec", "check_budget_evals", "flag"]

#: Default search budget of ``vntsmc tune`` in evaluation units (forward rollouts of the
#: training batch; a candidate with its gradient costs :data:`GRAD_COST`), shared
#: by the stages and methods it runs (compilation, the ς widening, validation, test and
#: figures come on top).
DEFAULT_BUDGET_EVALS = 1000
#: What ``vntsmc tune`` tunes: constant gains, a schedule, or both (then the lower
#: validation objective is kept and the constant gains are written too).
FORMS = ("constant", "schedule", "both")
DEFAULT_FORM = "both"
#: The schedule of ``--form schedule`` / ``both`` when none is given: 4 time knots over
#: the transient (the settle time, :data:`tuning.run.SCHEDULE_SPAN`), every schedulable
#: gain: 50 parameters that CMA-ES can tune in its share of the budget.  (16 knots, 170
#: parameters, zig-zagged by 5-10x between knots and missed joint 1's tracking and torque
#: variation targets; docs/tuning_targets.md.)
DEFAULT_SCHEDULE = {"knots": 4, "variable": "time", "fields": None}
#: Share of the budget of the constant stage of ``--form both``: 100 evaluations of the
#: default 1000, the schedule's CMA-ES the other 900.  (A quarter before; with
#: :data:`TUNE_TRAIN` it lowered the validation objective on 4 of 5 seeds and met the
#: tracking target on all 5; docs/tuning_targets.md.)
CONSTANT_SHARE = 0.1
#: Training realizations of ``vntsmc tune``: twice the other jobs' ``SPLIT_SIZES.train``
#: (16), so that a tuned schedule carries over to the validation arms (about 1.2x the CPU
#: time of 16; docs/tuning_targets.md).
TUNE_TRAIN = 32
#: Spread factor of ``vntsmc tune``'s training set (1: the uncertainty model as it is; the
#: validation, test and stress sets never change with it).
TRAIN_SCALE = 1.0
#: Search seconds per method and seed of the default comparison (5 seeds x 7 methods
#: fit in about 20 minutes on 2 CPU cores with compilation and scoring).
DEFAULT_COMPARE_BUDGET = 20.0
DEFAULT_COMPARE_METHODS = ("random", "cmaes", "gradient", "smoothed", "alpha", "ivw",
                           "hybrid")
#: The default with a schedule: sep-CMA-ES too (diagonal covariance, made for high
#: dimension), and guided ES (the gradient as a sampling subspace, made for a gradient
#: that is informative but biased), not ivw (its 17-point gradient queries).
SCHEDULE_COMPARE_METHODS = ("random", "cmaes", "sep-cmaes", "gradient", "smoothed", "alpha",
                            "hybrid", "guided")

#: The files a finished run leaves in its folder, per job: a folder holding one is not
#: written into again without ``overwrite`` (:func:`~vntsmc_cli.jobs.outdir.refuse_finished`;
#: a ``summary.json`` of ``vntsmc tune`` marked ``"interrupted"`` is a run to ``--resume``,
#: not a finished one).  ``vntsmc reproduce`` has none: its files are a function of its
#: options alone (no seed, no search), so a rerun rewrites the same report.
TUNE_FINISHED = ("summary.json",)
COMPARE_FINISHED = ("compare.json",)
STUDY_FINISHED = ("summary.json", "metrics.npz")


def check_budget_evals(value) -> None:
    """Refuse an evaluation budget that is not a whole number >= 1 (``ValueError`` naming
    ``--budget-evals``); ``None`` (no evaluation budget) passes.

    >>> check_budget_evals(300), check_budget_evals(300.0), check_budget_evals(None)
    (None, None, None)
    >>> check_budget_evals(1.5)
    Traceback (most recent call last):
    ...
    ValueError: --budget-evals must be a whole number of evaluations >= 1, got 1.5
    """
    if value is None:
        return
    ok = (isinstance(value, numbers.Real) and not isinstance(value, bool)
          and math.isfinite(value) and value >= 1 and float(value).is_integer())
    if not ok:
        raise ValueError(f"{flag('budget_evals')} must be a whole number of evaluations >= 1, "
                         f"got {value!r}")


@dataclass(frozen=True)
class CompareSpec:
    """Every option of the comparison, each default once (the flags of ``vntsmc
    tune-compare`` are these names with dashes)."""

    plant: str = "arm"
    controller: str = "avntsmc"
    methods: tuple | None = None  # None: DEFAULT_COMPARE_METHODS (SCHEDULE_COMPARE_METHODS)
    seeds: int = 5
    budget_seconds: float = DEFAULT_COMPARE_BUDGET
    budget_evals: float | None = None  # evaluation units instead of seconds (then not used)
    train: int = SPLIT_SIZES.train
    validate: int = SPLIT_SIZES.validate
    test: int = SPLIT_SIZES.test
    stress: int = SPLIT_SIZES.stress
    stress_factor: float = STRESS_FACTOR
    config: str | None = None
    out: str | Path = "results/tune-compare"
    diagnostics: bool = True
    progress: bool = True
    schedule: dict | None = None
    overwrite: bool = False  # replace a finished comparison in out (COMPARE_FINISHED)

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) a seed count below 1, a seconds budget
        not above 0, or an evaluation budget that is not a whole number >= 1."""
        if self.seeds < 1:
            raise ValueError(f"{flag('seeds')} must be >= 1, got {self.seeds}")
        if not (math.isfinite(self.budget_seconds) and self.budget_seconds > 0):
            raise ValueError(f"{flag('budget_seconds')} must be a finite number > 0, got "
                             f"{self.budget_seconds:g}")
        check_budget_evals(self.budget_evals)


def flag(option: str) -> str:
    """The command-line flag of a job option: ``budget_evals`` -> ``--budget-evals``."""
    return "--" + option.replace("_", "-")


@dataclass(frozen=True)
class TuneSpec:
    """Every option of the tuning job, each default once (their use:
    :func:`~vntsmc_cli.jobs.tune.run_tuning`; the flags of ``vntsmc tune`` are these names
    with dashes)."""

    config: str | None = None  # tuning config file (JSON or TOML)
    controller: str = "avntsmc"
    init: str = "paper"  # "paper" (the scenario's preset of that controller) or a gains file
    method: str = "auto"
    schedule_method: str | None = None  # the schedule stage's methods (None: as method)
    train: int = TUNE_TRAIN
    validate: int = SPLIT_SIZES.validate
    test: int = SPLIT_SIZES.test
    stress: int = SPLIT_SIZES.stress
    stress_factor: float = STRESS_FACTOR
    train_scale: float = TRAIN_SCALE  # the training set's spread factor (tuning.run.setup)
    form: str | None = None  # None: "schedule" when a schedule is given, else DEFAULT_FORM
    budget_evals: float | None = None  # None (and no budget_seconds): DEFAULT_BUDGET_EVALS
    budget_seconds: float | None = None
    constant_share: float = CONSTANT_SHARE  # the constant stage's share of a "both" budget
    seed: int = 0
    out: str | Path = "results/tune"
    resume: bool = False
    plant: str = "arm"
    schedule: dict | None = None  # {"knots", "variable", "fields", "span"}; tuning.run.setup
    distributed: bool = False
    progress: bool = True
    figures: bool = True
    overwrite: bool = False  # replace a finished run in out (TUNE_FINISHED)
    # counterexample-guided tuning (vntsmc_cli.jobs.robust_report, tuning.robust)
    robust: bool = False  # rounds of search and attacks on the incumbent
    robust_rounds: int = 4  # at most this many rounds per stage
    robust_plants: int = 2  # attacks (worst plants) per round
    robust_attack_evals: float = 512.0  # attack evaluations per round (charged to the budget)
    robust_scale: float | None = None  # the attacked box's scale (None: stress_factor)
    robust_attack_method: str = "gradient"  # the rounds' attack (tuning.attack.METHODS)
    final_attack_evals: float = 512.0  # the attack on the shipped gains (0: off)
    final_attack_method: str = "random"  # its method (tuning.attack.METHODS; docs/verify.md)

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) an unknown form, an evaluation budget
        that is not a whole number >= 1 or a constant share outside (0, 1), before
        anything starts."""
        if self.form is not None and self.form not in FORMS:
            raise ValueError(f"{flag('form')} must be one of {', '.join(FORMS)}, got "
                             f"{self.form!r}")
        check_budget_evals(self.budget_evals)
        c = self.constant_share
        if not (isinstance(c, numbers.Real) and math.isfinite(c) and 0 < c < 1):
            raise ValueError(f"{flag('constant_share')} must be a number in (0, 1), got {c!r}")


def _check_host_devices(count: int | None) -> None:
    if count is not None and count < 1:
        raise ValueError(f"{flag('host_devices')} must be >= 1")


@dataclass(frozen=True)
class StudySpec:
    """Every option of the study job, each default once (its use:
    :func:`~vntsmc_cli.jobs.study.study_job`; the flags of ``vntsmc study`` are these names
    with dashes, ``controllers`` and ``gains`` repeated ``--controller`` and ``--gains``)."""

    plant: str = "arm"  # a registered scenario
    config: str | None = None  # uncertainty file (.toml or .json); None: the scenario's default
    controllers: tuple = ()  # scenario controllers; () and no gains: all of them
    gains: tuple = ()  # gains files, each named by its file stem
    realizations: int = 1024
    seed: int = 0
    horizon: float | None = None  # None: the scenario's study horizon
    settle_time: float | None = None  # None: the scenario's, or half a horizon given
    tolerance: float = 0.01
    chunk: int = 256  # realizations per compiled call and per checkpointed chunk
    bands: int = 128  # realizations of the band figures (0: none)
    out: str | Path = "results/study"
    resume: bool = False
    host_devices: int | None = None  # None: the CPU cores (1 per process when distributed)
    distributed: bool = False
    overwrite: bool = False  # replace a finished study in out (STUDY_FINISHED)

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) a horizon, settle time or tolerance
        that is not a finite number in its range, a count below 1, before anything starts."""
        finite = {"horizon": (self.horizon, "> 0"), "settle_time": (self.settle_time, ">= 0"),
                  "tolerance": (self.tolerance, "> 0")}
        for option, (value, rng) in finite.items():
            if value is None:
                continue
            ok = math.isfinite(value) and (value > 0 if rng == "> 0" else value >= 0)
            if not ok:
                raise ValueError(f"{flag(option)} must be a finite number {rng}, got {value:g}")
        for option in ("realizations", "chunk"):
            if getattr(self, option) < 1:
                raise ValueError(f"{flag(option)} must be >= 1")
        _check_host_devices(self.host_devices)


@dataclass(frozen=True)
class ReproduceSpec:
    """Every option of the reproduction job, each default once (its use:
    :func:`~vntsmc_cli.jobs.reproduce.reproduce_job`; the flags of ``vntsmc reproduce``
    are these names with dashes, ``gains`` a repeated ``--gains``, ``variants`` off with
    ``--no-variants``)."""

    out: str | Path = "results/reproduce"
    horizon: float = 6.0  # simulated seconds (the paper shows 6 s)
    gains: tuple = ()  # gains files simulated too, each named by its file stem
    variants: bool = True  # the equation-option and varsigma variants section

    def check(self, sampling_period: float) -> None:
        """Refuse a horizon that is not a finite number of seconds > 0, or that holds fewer
        than the two samples the report's metrics need (``ValueError`` naming the option)."""
        horizon, option = self.horizon, flag("horizon")
        if not (math.isfinite(horizon) and horizon > 0):
            raise ValueError(f"{option} must be a finite number > 0, got {horizon:g}")
        if round(horizon / sampling_period) < 2:
            raise ValueError(f"{option} must be at least {2 * sampling_period:g} s (two "
                             f"samples of {sampling_period * 1e3:g} ms), got {horizon:g}")


#: The formats of ``vntsmc export``: a CSV table, a C header.
EXPORT_FORMATS = ("csv", "c")


@dataclass(frozen=True)
class ExportSpec:
    """Every option of the export job, each default once (its use:
    :func:`~vntsmc_cli.jobs.export.export_job`; the flags of ``vntsmc export`` are these
    names with dashes)."""

    gains: str | Path | None = None  # the gains file (JSON, constant or scheduled); required
    format: str = "csv"  # one of EXPORT_FORMATS
    out: str | Path | None = None  # None: the gains file with .csv / .h; "-": standard output
    plant: str = "arm"  # the scenario the gains are for (its Ts, input limit, DOF count)
    horizon: float | None = None  # a time schedule's table to this time [s] (None: last knot)

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) a missing gains file name, an unknown
        format, a horizon that is not a finite number > 0."""
        if self.gains is None or str(self.gains) == "":
            raise ValueError(f"{flag('gains')} FILE is required")
        if self.format not in EXPORT_FORMATS:
            raise ValueError(f"{flag('format')} must be one of {', '.join(EXPORT_FORMATS)}, "
                             f"got {self.format!r}")
        h = self.horizon
        if h is not None and not (isinstance(h, numbers.Real) and math.isfinite(h) and h > 0):
            raise ValueError(f"{flag('horizon')} must be a finite number of seconds > 0, got {h}")


@dataclass(frozen=True)
class BenchSpec:
    """Every option of the benchmark job, each default once (its use:
    :func:`~vntsmc_cli.jobs.bench.bench_job`; the flags of ``vntsmc bench`` are these names
    with dashes, ``grad`` off with ``--no-grad``)."""

    batch: tuple = (1, 64, 1024)  # batch sizes
    horizon: float = 4.0  # simulated seconds (8000 steps at 0.5 ms)
    dtype: str = "float64"
    grad: bool = True  # time value_and_grad too
    direct_disturbance: bool = False  # the disturbance evaluated at every RK4 stage
    schedule_knots: int = 16  # the tuner's gradient of a K-knot time schedule (0: skip)
    json: bool = False  # one JSON object per configuration on stdout, nothing else
    out: str | Path = "results/bench"  # where bench.json is written
    host_devices: int | None = None  # None: the CPU cores

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) a count out of its range."""
        if any(b < 1 for b in self.batch):
            raise ValueError(f"{flag('batch')} sizes must be >= 1")
        if self.schedule_knots < 0:
            raise ValueError(f"{flag('schedule_knots')} must be >= 0")
        _check_host_devices(self.host_devices)


#: The attack methods of ``vntsmc verify`` (:data:`tuning.attack.METHODS`, repeated here so
#: that ``--help`` loads no JAX).
VERIFY_METHODS = ("gradient", "random", "cmaes")
#: Evaluations per method of the default ``vntsmc verify`` (forward rollouts of one
#: realization; a gradient costs ``tuning.attack.GRAD_COST``).  Sized for the issue's 60 s
#: for the default run, three methods on the arm, on 2 CPU cores; ``docs/verify.md`` has
#: the measurements (not met on the loaded machine: compilation dominates).
DEFAULT_VERIFY_BUDGET = 400


@dataclass(frozen=True)
class VerifySpec:
    """Every option of the verification job, each default once (its use:
    :func:`~vntsmc_cli.jobs.verify.verify_job`; the flags of ``vntsmc verify`` are these
    names with dashes, ``fix`` a repeated ``--fix NAME=Z``)."""

    gains: str | Path | None = None  # gains JSON file (required)
    plant: str = "arm"
    config: str | None = None  # uncertainty file; None: the scenario's default model
    scale: float = 1.0  # every spread times this (1.5: a tuning run's stress set)
    budget_evals: float = DEFAULT_VERIFY_BUDGET  # per method
    seed: int = 0
    methods: tuple = VERIFY_METHODS
    falsify: bool = False  # each method stops at its first failing plant
    fix: tuple = ()  # ("name=z", ...): coordinates held at a value of z
    horizon: float | None = None  # None: the scenario's validation horizon (tuning defaults)
    settle_time: float | None = None  # None: the scenario's tuning settle time
    out: str | Path = "results/verify"
    overwrite: bool = False
    progress: bool = True
    figures: bool = True

    def fixed(self) -> dict:
        """``fix`` as ``{name: z}`` (``ValueError`` for a malformed entry or a z outside
        [-1, 1]; the names are checked against the box by the job)."""
        out = {}
        for item in self.fix:
            name, sep, value = str(item).partition("=")
            try:
                z = float(value)
            except ValueError:
                z = math.nan
            if not sep or not name.strip() or not math.isfinite(z):
                raise ValueError(f"{flag('fix')} takes NAME=Z with Z a number in [-1, 1], "
                                 f"got {item!r}")
            if not -1.0 <= z <= 1.0:
                raise ValueError(f"{flag('fix')} {name.strip()}: z must lie in [-1, 1], got {z:g}")
            out[name.strip()] = z
        return out

    def check(self) -> None:
        """Refuse (``ValueError`` naming the option) bad values before any work."""
        if self.gains is None:
            raise ValueError(f"{flag('gains')} FILE is required")
        if not Path(self.gains).is_file():
            raise FileNotFoundError(f"{flag('gains')}: no such file: {self.gains}")
        if self.config is not None and not Path(self.config).is_file():
            raise FileNotFoundError(f"{flag('config')}: no such file: {self.config}")
        if not (isinstance(self.scale, int | float) and math.isfinite(self.scale)
                and self.scale > 0):
            raise ValueError(f"{flag('scale')} must be a finite number > 0, got {self.scale!r}")
        b = self.budget_evals
        if not (isinstance(b, int | float) and math.isfinite(b) and b >= 1
                and float(b).is_integer()):
            raise ValueError(f"{flag('budget_evals')} must be a whole number of evaluations "
                             f">= 1, got {b!r}")
        if not self.methods:
            raise ValueError(f"{flag('methods')} needs at least one method")
        for m in self.methods:
            if m not in VERIFY_METHODS:
                raise ValueError(f"{flag('methods')}: unknown method {m!r}; choose from "
                                 f"{', '.join(VERIFY_METHODS)}")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError(f"{flag('methods')}: a method is named twice")
        for option in ("horizon", "settle_time"):
            v = getattr(self, option)
            if v is not None and not (math.isfinite(v) and (v > 0 if option == "horizon"
                                                            else v >= 0)):
                raise ValueError(f"{flag(option)} must be a finite number "
                                 f"{'> 0' if option == 'horizon' else '>= 0'}, got {v!r}")
        self.fixed()
