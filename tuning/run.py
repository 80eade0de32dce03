"""The parts of a tuning job: its config, its problem, the shared start, its methods, scores.

The job that puts them together, writes its files and reports is ``vntsmc tune``
(:mod:`vntsmc_cli.jobs.tune`); ``vntsmc tune-compare`` uses the same parts.

Config file (JSON or TOML) keys, all optional: ``train_horizon``, ``validate_horizon``,
``weights`` (fields of :class:`~tuning.objective.Weights`), ``gradient`` (fields of
:class:`~tuning.problem.GradientOptions`), ``methods`` (a table per method name of
keyword arguments of its factory in :data:`tuning.methods.METHODS`, e.g.
``[methods.cmaes] sigma = 0.5``), ``uncertainty`` (the study's uncertainty model:
a path to a ``vntsmc study --config`` file, relative to the config file, or the same
table inline; default :func:`~vntsmc_jax.default_uncertainty`), ``free`` (list of gain
names), ``continuation`` (bool).  Unknown keys are errors.

Realizations are the study's: validation is exactly
``sample_realizations(unc, jax.random.key(seed), validate, scenario)``, the set that
``vntsmc study --seed SEED --realizations VALIDATE`` draws; training uses the key
``fold_in(key(seed), 1)``, so the two sets are independent.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np

from vntsmc_jax import (
    default_uncertainty,
    failures,
    get_scenario,
    law_of,
    load_gains,
    load_uncertainty,
    metrics_window,
    study_loop,
)
from vntsmc_jax.io import atomic_write_text, read_config
from vntsmc_jax.uncertainty import scale_uncertainty, uncertainty_from_dict

from .baseline import continuation
from .defaults import tuning_defaults
from .driver import RESTART_SEED_STEP, RunResult, run_method
from .evaluator import ProblemEvaluator
from .methods import METHODS
from .objective import Weights, metrics_config
from .parameterization import parameterize, raw_from_json, raw_to_json, to_raw
from .problem import GradientOptions, TuningProblem
from .scores import metric_row, trajectories
from .splits import SPLIT_SIZES, STRESS_FACTOR, Splits, make_splits

__all__ = ["AUTO_METHODS", "AUTO_SCHEDULE_METHODS", "DEFAULT_RISK", "SCHEDULE_SPAN",
           "check_budget", "check_inputs", "default_horizons", "horizon_check", "load_config",
           "perturbation_degradation", "resolve_methods", "run_methods", "schedule_config",
           "score", "setup", "stop_rule", "uncertainty_of", "widen"]

Log = Callable[[str], None]


def _plain(option: str) -> str:
    """How errors name an option by default: by its parameter name."""
    return option

#: Risk measure of the training and validation objective of a tuning job when the config
#: names none: CVaR_0.25, the mean loss of the worst quarter of the realizations
#: (:func:`~tuning.objective.risk`).  Over seeds 0-4 of ``python benchmarks/tune_default.py``
#: at commit 07fa6be the mean let 9 of 320 stress realizations fail (1, 3, 1, 4, 0 per
#: seed), CVaR none; at the current code CVaR let 3 of 128 fail over seeds 0-1
#: (``docs/measurements.md``).
DEFAULT_RISK = "cvar"
#: What ``--method auto`` runs on constant gains (the methods share the budget and the
#: lowest validation objective is kept): random search alone, the best single method on
#: the most seeds in ``vntsmc tune-compare``; a random search + CMA-ES portfolio had a
#: lower median but matched the best single method on fewer seeds (docs/tuning.md).
AUTO_METHODS = ("random",)
#: What ``--method auto`` runs on a gain schedule (``--schedule K``): CMA-ES, chosen when it
#: was ahead of the hybrid and random search on every seed of ``vntsmc tune-compare
#: --schedule 16`` at 90 s (3 seeds).  On 10 seeds sep-CMA-ES has the lowest median at 20 s
#: and at 90 s, where full CMA-ES is `worse` than it (docs/measurements.md); the default
#: stays until ``benchmarks/tune_default.py`` (the README's tuning table, docs/tuning.md) is
#: rerun with it.
AUTO_SCHEDULE_METHODS = ("cmaes",)

#: Time knots span the transient by default: ``[0, settle_time]`` of the objective (or this
#: fraction of the training horizon when the settle time is 0).  A time schedule is
#: constant after its last knot, so the whole tracking window of every training run
#: trains that constant tail, which is what the controller uses for the rest of any longer
#: run.  (Knots over half the training horizon left the tail worse after the training
#: horizon than before it: test MSE ratio 1.34 on joint 1 for seeds 0 and 1, against
#: 0.96 with knots over the settle time; ``docs/measurements.md``.)
SCHEDULE_SPAN = 0.5

_TOP = {"train_horizon", "validate_horizon", "weights", "gradient", "methods", "uncertainty",
        "train_uncertainty", "free", "continuation"}
_SECTIONS = {"weights": Weights, "gradient": GradientOptions}


def load_config(path) -> dict:
    """Read and validate a tuning config file (``.json`` or ``.toml``)."""
    if path is None:
        return {}
    cfg = read_config(path)
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: the config must be an object")
    for key in ("uncertainty", "train_uncertainty"):
        if key in cfg:
            u = cfg[key]
            if isinstance(u, str):
                cfg[key] = str((Path(path).parent / u).resolve())
            elif not isinstance(u, dict):
                raise ValueError(f"{path}: {key!r} must be a file name or a table/object")
    bad = set(cfg) - _TOP
    if bad:
        raise ValueError(f"{path}: unknown config keys {sorted(bad)}; allowed {sorted(_TOP)}")
    if "methods" in cfg:
        if not isinstance(cfg["methods"], dict) or not all(
                isinstance(v, dict) for v in cfg["methods"].values()):
            raise ValueError(f"{path}: 'methods' must be a table of tables (one per method)")
        unk = set(cfg["methods"]) - set(METHODS)
        if unk:
            raise ValueError(f"{path}: unknown methods {sorted(unk)}; allowed {list(METHODS)}")
    for sec, cls in _SECTIONS.items():
        if sec in cfg:
            if not isinstance(cfg[sec], dict):
                raise ValueError(f"{path}: {sec!r} must be a table/object")
            unk = set(cfg[sec]) - set(cls._fields)
            if unk:
                raise ValueError(f"{path}: unknown {sec} keys {sorted(unk)}; "
                                 f"allowed {list(cls._fields)}")
    return cfg


def _section(cfg, name, **override):
    d = dict(cfg.get(name, {}))
    d.update({k: v for k, v in override.items() if v is not None})
    for k, v in d.items():
        if isinstance(v, list):
            d[k] = tuple(v)
    return _SECTIONS[name](**d)


def default_horizons(scenario, cfg: dict | None = None) -> tuple[float, float, float]:
    """``(train_horizon, validate_horizon, settle_time)`` [s] of a tuning job.

    Config values win.  Defaults: the arm 2 s / 4 s / 0.5 s (the paper's transient is
    over in ~0.5 s); any other scenario half its horizon for training and validation
    and a tenth of its horizon as settle time (the spacecraft: 15 s / 15 s / 3 s for a
    30 s scenario that settles in ~10 s).

    >>> from vntsmc_jax import get_scenario
    >>> default_horizons(get_scenario("arm"))
    (2.0, 4.0, 0.5)
    """
    cfg = cfg or {}
    th, vh, st = tuning_defaults(scenario)
    st = cfg.get("weights", {}).get("settle_time", st)
    return (float(cfg.get("train_horizon", th)), float(cfg.get("validate_horizon", vh)),
            float(st))


def uncertainty_of(cfg: dict, scenario, key: str = "uncertainty"):
    """The config's uncertainty model (file, inline table or the scenario default);
    ``key="train_uncertainty"``: the training set's, where the config gives one (else
    ``None``)."""
    u = cfg.get(key)
    if u is None and key != "uncertainty":
        return None
    if u is None:
        return default_uncertainty(scenario)
    if isinstance(u, str):
        return load_uncertainty(u, scenario)
    return uncertainty_from_dict(u, scenario)


def resolve_methods(method, scheduled: bool = False) -> tuple[str, ...]:
    """``"auto"``, one name, a comma-separated list or a sequence -> method names.

    ``"auto"``: :data:`AUTO_METHODS`, or :data:`AUTO_SCHEDULE_METHODS` when ``scheduled``.
    """
    if method in (None, "auto"):
        return AUTO_SCHEDULE_METHODS if scheduled else AUTO_METHODS
    names = tuple(method.split(",")) if isinstance(method, str) else tuple(method)
    names = tuple(n.strip() for n in names if n.strip())
    bad = [n for n in names if n not in METHODS]
    if bad or not names:
        raise ValueError(f"unknown method(s) {bad}; choose from auto, {', '.join(METHODS)}")
    return names


def perturbation_degradation(ev: ProblemEvaluator, theta, *, sigma: float = 0.05,
                             samples: int = 8, seed: int = 0, batch: int | None = None) -> dict:
    """How the training objective degrades under log-gain perturbations ``θ + σ ε``.

    Returns ``{"sigma", "at_point", "median", "worst"}`` (training objective at θ, median
    and worst over ``samples`` perturbations, scored in batched calls).  ``batch``: score
    them in calls of this many candidates (padded with θ), the size the search compiled,
    instead of compiling a program for ``samples + 1``.
    """
    rng = np.random.default_rng(seed)
    pts = np.asarray(theta)[None] + sigma * rng.standard_normal((samples, ev.dim))
    pts = np.vstack([np.asarray(theta)[None], pts])
    n = pts.shape[0]
    if batch:
        pad = (-n) % int(batch)
        pts = np.vstack([pts, np.repeat(pts[:1], pad, axis=0)])
        f = np.concatenate([ev.losses(pts[i:i + int(batch)])
                            for i in range(0, pts.shape[0], int(batch))])[:n]
    else:
        f = ev.losses(pts)
    f = np.where(np.isfinite(f), f, np.inf)
    return {"sigma": sigma, "at_point": float(f[0]), "median": float(np.median(f[1:])),
            "worst": float(np.max(f[1:]))}


def score(pb, gains, splits: Splits, sets=("validate", "test", "stress")) -> dict:
    """``{set: metric_row}`` of ``gains`` on the named splits (each scored once, exactly)."""
    out = {}
    for which in sets:
        batch = getattr(splits, which)
        v, _, m = pb.objective(gains, batch, "validate")
        out[which] = metric_row(which, v, m, pb.weights.lost_error)
    return out


def _check_factor(value, option: str, name: Callable[[str], str], *, zero: bool) -> None:
    """Raise ValueError unless ``value`` is a finite number > 0 (``>= 0`` with ``zero``)."""
    try:
        v = float(value)
        ok = math.isfinite(v) and (v >= 0 if zero else v > 0)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name(option)} must be a finite number {'>=' if zero else '>'} 0, "
                         f"got {value!r}")


def check_inputs(controller, train, validate, test, stress, stress_factor=STRESS_FACTOR, *,
                 name: Callable[[str], str] = _plain, train_scale=1.0) -> None:
    """Raise ValueError for a job's controller, set sizes, stress factor or training scale
    out of range; ``name(option)`` is how the message names the option (the CLI passes its
    flags)."""
    _check_factor(stress_factor, "stress_factor", name, zero=True)
    if controller not in ("avntsmc", "ntsmc"):
        raise ValueError(f"{name('controller')} must be avntsmc or ntsmc, got {controller!r}")
    for option, v in (("train", train), ("validate", validate), ("test", test),
                      ("stress", stress)):
        if int(v) < 1:
            raise ValueError(f"{name(option)} must be >= 1, got {v}")
    _check_factor(train_scale, "train_scale", name, zero=False)


def check_budget(budget_evals, budget_seconds, *, name: Callable[[str], str] = _plain) -> None:
    """Raise ValueError for an evaluation budget below 1 or a seconds budget not above 0."""
    if budget_evals is not None and not (math.isfinite(float(budget_evals))
                                         and float(budget_evals) >= 1):
        raise ValueError(f"{name('budget_evals')} must be a finite number >= 1, "
                         f"got {budget_evals}")
    if budget_seconds is not None and not (math.isfinite(float(budget_seconds))
                                           and float(budget_seconds) > 0):
        raise ValueError(f"{name('budget_seconds')} must be a finite number > 0, "
                         f"got {budget_seconds}")


def setup(*, config=None, controller="avntsmc", init="paper", train=SPLIT_SIZES.train,
          validate=SPLIT_SIZES.validate, test=SPLIT_SIZES.test, stress=SPLIT_SIZES.stress,
          seed=0, plant="arm", stress_factor=STRESS_FACTOR, schedule=None, distributed=False,
          name: Callable[[str], str] = _plain, candidate_devices=None, train_scale=1.0):
    """The scenario, initial gains, splits, problem and evaluator of a tuning job.

    ``distributed``: the training set is one global batch over every device of every
    process (:func:`~tuning.splits.make_splits` ``global_train``), so the training
    objective and its gradient are cross-process reductions.

    ``schedule``: tune a gain schedule instead of constant gains, ``{"knots": K,
    "variable": "time" | "error", "fields": (...), "span": S}``
    (:func:`~tuning.parameterization.parameterize`; K time knots spread over ``[0, S]``,
    by default ``[0, settle_time]`` (:data:`SCHEDULE_SPAN`), so that the constant tail
    after the last knot is trained too).

    ``train_scale``: draw the training set from the uncertainty model with every spread
    times this factor (the same draws pushed outward: common random numbers); validation,
    test and stress are drawn as documented whatever it is.  A config's
    ``train_uncertainty`` (a file or a table, as ``uncertainty``) is the training set's
    model instead (``train_scale`` then scales it); validation, test and stress keep
    ``uncertainty``.
    ``name(option)``: how errors name an option (:func:`check_inputs`).
    ``candidate_devices``: spread each forward query's candidates over these devices
    (:class:`~tuning.evaluator.ProblemEvaluator`; ``None``: one device), and each
    validation, test or stress evaluation's realizations
    (:class:`~tuning.problem.TuningProblem` ``devices``).
    """
    cfg = load_config(config)
    check_inputs(controller, train, validate, test, stress, stress_factor, name=name,
                 train_scale=train_scale)
    sc = get_scenario(plant)
    if init == "paper":
        g0 = sc.gains[sc.preset(controller)]
    else:
        g0 = load_gains(init, n=sc.plant.n)
        if law_of(g0) != controller:
            raise ValueError(f"{init}: gains are not {controller} gains")
    th, vh, settle = default_horizons(sc, cfg)
    wcfg = cfg.get("weights", {})
    weights = _section(cfg, "weights", settle_time=settle,
                       lost_error=wcfg.get("lost_error", sc.lost_threshold()),
                       risk=wcfg.get("risk", DEFAULT_RISK))
    gopts = _section(cfg, "gradient")
    unc = uncertainty_of(cfg, sc)
    if schedule is not None and (schedule.get("variable") or "time") == "time":
        span = schedule.get("span")
        if span is None:
            span = settle if settle > 0 else SCHEDULE_SPAN * th
        elif not (math.isfinite(float(span)) and 0 < float(span) <= th):
            raise ValueError(f"{name('schedule_span')} must lie in (0, train horizon = "
                             f"{th:g} s], got {span}")
        schedule = {**schedule, "span": float(span)}
    par = parameterize(g0, free=cfg.get("free"), schedule=schedule, horizon=th)
    train_unc = uncertainty_of(cfg, sc, "train_uncertainty")
    if train_unc is not None and train_unc.has_measurement_noise != unc.has_measurement_noise:
        raise ValueError("the config's train_uncertainty must have measurement noise where "
                         "its uncertainty has it, and only there (one measurement stage)")
    if float(train_scale) != 1.0:
        train_unc = scale_uncertainty(unc if train_unc is None else train_unc,
                                      float(train_scale))
    splits = make_splits(unc, sc, seed=seed, train=train, validate=validate, test=test,
                         stress=stress, stress_factor=stress_factor,
                         train_uncertainty=train_unc, global_train=distributed)
    pb = TuningProblem(sc, par, splits.train, splits.validate, weights=weights,
                       gradient=gopts, measurement_noise=unc.has_measurement_noise,
                       train_horizon=th, validate_horizon=vh, devices=candidate_devices)
    return {"cfg": cfg, "scenario": sc, "g0": g0, "par": par, "splits": splits, "problem": pb,
            "evaluator": ProblemEvaluator(pb, devices=candidate_devices),
            "uncertainty": unc}


def widen(job, *, out: Path, resume: bool, log: Log | None = None
          ) -> tuple[np.ndarray, list, float]:
    """The shared start of every method: ς widened by forward simulations (stage 0).

    Writes ``out/widened_raw.json`` (process 0) and reads it back on ``resume``; ``log``
    receives a line per step (``None``: quiet).
    """
    pb, ev = job["problem"], job["evaluator"]
    t0 = time.time()
    raw0 = to_raw(job["par"])
    scores = []
    wide_file = out / "widened_raw.json"
    if resume and wide_file.exists():
        raw0 = raw_from_json(job["par"], json.loads(wide_file.read_text()))
    elif job["cfg"].get("continuation", True):
        if log is not None:
            log("start: widening the boundary layer ς (forward simulations only):")
        raw0, scores = continuation(pb, raw0, log=log, losses=_widening_losses(ev))
        if jax.process_index() == 0:
            atomic_write_text(wide_file, json.dumps(raw_to_json(raw0)))
    return ev.flatten(raw0), scores, time.time() - t0


#: Candidates per call of the ς widening: the random search's default population (the
#: constant stage's default method), so the widening and the search share one program.
WIDEN_BATCH = 8


def _widening_losses(ev: ProblemEvaluator):
    """The widening's ``losses``: the evaluator's batched forward, in calls of
    :data:`WIDEN_BATCH` candidates (the last padded with its first point)."""
    def losses(stacked: dict) -> np.ndarray:
        k = len(jax.tree_util.tree_leaves(stacked)[0])
        pts = np.stack([ev.flatten(jax.tree.map(lambda v, i=i: v[i], stacked))
                        for i in range(k)])
        pad = (-k) % WIDEN_BATCH
        pts = np.vstack([pts, np.repeat(pts[:1], pad, axis=0)])
        return np.concatenate([ev.losses(pts[i:i + WIDEN_BATCH])
                               for i in range(0, pts.shape[0], WIDEN_BATCH)])[:k]

    return losses


def _row(name, res: RunResult, scores: dict, degradation: dict | None) -> dict:
    r = {"method": name, "uses_gradient": res.uses_gradient, "train": res.train,
         "validation": res.validation, "evaluations": res.evaluations,
         "queries": res.queries, "gradient_evaluations": res.gradient_evaluations,
         "compile_seconds": res.compile_seconds, "search_seconds":
         res.eval_seconds + res.method_seconds, "validation_seconds": res.validation_seconds,
         "wall_seconds": res.wall_seconds, "stop": res.stop, "skipped": res.skipped,
         "units": res.units, "restarts": res.restarts}
    for which in ("test", "stress"):
        r[f"{which}_objective"] = scores[which]["objective"]
        r[f"{which}_diverged"] = scores[which]["diverged"]
        r[f"{which}_lost"] = scores[which]["lost"]
        r[f"{which}_failed"] = scores[which]["failed"]
        r[f"{which}_metrics"] = scores[which]
    r["evaluations_per_second"] = (res.evaluations / r["search_seconds"]
                                   if r["search_seconds"] > 0 else None)
    if degradation is not None:
        r["perturbation"] = degradation
    return r


def stop_rule(res: RunResult | None = None) -> str:
    """The documented stop rule of a method run by :func:`run_methods` (``summary.json``)."""
    rule = ("stops when its budget is spent (a query is not started when less than half of "
            "it fits); after 5 validations in a row without improvement, or when the method "
            "converges, it restarts from the best validated point with a new seed "
            f"(seed + {RESTART_SEED_STEP} r) while budget is left")
    if res is not None:
        rule += f"; this run: stopped on {res.stop} after {res.restarts} restart(s)"
    return rule


def run_methods(job, methods, theta0, *, budget: float | None = None, seed: int,
                out: Path | None, resume: bool, progress: bool, robustness: bool = True,
                budget_evals: float | None = None, prefix: str = "",
                restarts: bool = True, log: Log | None = None) -> tuple[dict, dict]:
    """Run each method from ``theta0`` for its budget; score on the test and stress sets.

    ``budget_evals`` (evaluation units, deterministic) and/or ``budget`` (search seconds)
    per method; ``restarts``: restart on patience while budget is left (:func:`stop_rule`).
    ``prefix`` names the rows, files and checkpoints (``"schedule:"`` in a portfolio).
    ``progress``: the driver's meter; ``log``: a line per method (``None``: quiet).

    Returns ``({name: row}, {name: RunResult})``.
    """
    ev, pb, splits = job["evaluator"], job["problem"], job["splits"]
    rows, results = {}, {}
    seconds = math.inf if budget is None else float(budget)
    for name in methods:
        label = f"{prefix}{name}"
        if log is not None:
            what = (f"{budget_evals:.0f} evaluations" if budget_evals is not None
                    else f"{seconds:.0f} s")
            log(f"{label}: {what} of search from the shared start")
        settings = dict(job["cfg"].get("methods", {}).get(name, {}))
        ev.reset_usage()
        res = run_method(METHODS[name](**settings), ev, theta0, budget_seconds=seconds,
                         budget_evals=budget_evals, seed=seed, restarts=restarts,
                         out=out, resume=resume, progress=progress, label=label,
                         agree=_agree_with_process_0() if jax.process_count() > 1 else None,
                         write_checkpoint=jax.process_index() == 0)
        results[label] = res
        # The driver already has the validation objective of res.theta: score the rest.
        scores = score(pb, ev.gains(res.theta), splits, ("test", "stress"))
        sizes = [k for k, grad in ev.used if not grad]  # the search's compiled batch
        deg = (perturbation_degradation(ev, res.theta, seed=seed,
                                        batch=max(sizes) if sizes else None)
               if robustness else None)
        rows[label] = _row(label, res, scores, deg)
        rows[label]["stop_rule"] = stop_rule(res)
        # The evaluator is shared: a shape another method compiled first still costs this
        # method its compile time (what it would pay alone); the driver's own count is kept.
        rows[label]["compile_seconds"] = ev.usage_compile_seconds()
        rows[label]["compile_seconds_paid"] = res.compile_seconds
        if res.interrupted:
            break
    return rows, results


def horizon_check(job, gains, which: str = "test", recorded=None) -> dict:
    """Tracking before and after the training horizon on the test set (or the split
    ``which``: ``"validate"`` for decisions).

    Per DOF, the mean tracking MSE over ``[settle, T_train]`` (``before``) and over
    ``[T_train, T_validate]`` (``after``) of the realizations that did not fail, and
    ``ratio = after / before``: a controller tuned for the whole run keeps it near 1 or
    below (a time schedule that is constant after its last knot, say, is trained there).

    Both windows come from one recorded run of each realization of the set on the
    evaluation loop (``T_validate``, every sample): ``recorded``, a
    :class:`~vntsmc_jax.Trajectory` batch of the set's rows (its fields ``e`` (B, N, n) and
    ``diverged`` (B,) are read; ``vntsmc tune`` passes its figures' run, which records the
    whole test set), or recorded here (:func:`~tuning.scores.trajectories`).  The windows
    are the metrics' settled windows
    (:func:`~vntsmc_jax.metrics_window`, the settle time and ``T_train``), and a
    realization fails as :func:`~vntsmc_jax.failures` says: it diverged, or its error
    after the settle time is not below ``lost_error``; it is left out.
    """
    pb, sc, splits = job["problem"], job["scenario"], job["splits"]
    dt = float(sc.sampling_period)
    th = pb.train_loop.num_steps * dt
    vh = pb.eval_loop.num_steps * dt
    out = {"train_horizon": th, "validate_horizon": vh,
           "settle_time": float(pb.weights.settle_time)}
    if not vh > th:
        return {**out, "before": None, "after": None, "ratio": None}
    batch = getattr(splits, which)
    if recorded is None:
        loop = study_loop(sc, gains, horizon=vh, measurement_noise=pb.measurement_noise)
        recorded = trajectories(loop, gains, batch)
    N = pb.eval_loop.num_steps
    e = np.asarray(recorded.e)
    B = jax.tree_util.tree_leaves(batch)[0].shape[0]
    if e.shape[:2] != (B, N):
        raise ValueError(f"recorded: {B} runs of {N} samples expected, got {e.shape[:2]}")
    k_settle = metrics_window(N, dt, None, metrics_config(pb.weights)).late_from
    k_train = metrics_window(N, dt, None,
                             metrics_config(pb.weights._replace(settle_time=th))).late_from
    # failures() of the recorded run: its diverged flags, and max_error_settled (n,) per
    # realization (a non-finite error stays non-finite: lost); a non-finite error is left
    # out also without a lost_error
    settled = e[:, k_settle:]
    fl = failures(SimpleNamespace(diverged=np.asarray(recorded.diverged, bool),
                                  max_error_settled=np.abs(settled).max(axis=1)),
                  pb.weights.lost_error)
    ok = ~np.asarray(fl.failed) & np.isfinite(settled).all(axis=(1, 2))
    if not ok.any():
        return {**out, "before": None, "after": None, "ratio": None, "used": 0}
    before = (e[ok, k_settle:k_train] ** 2).mean(axis=1).mean(0)
    after = (e[ok, k_train:] ** 2).mean(axis=1).mean(0)
    ratio = np.where(before > 0, after / np.where(before > 0, before, 1.0), np.inf)
    return {**out, "before": before.tolist(), "after": after.tolist(), "ratio": ratio.tolist(),
            "used": int(ok.sum())}


def _agree_with_process_0():
    """``agree`` of :func:`~tuning.driver.run_method`: process 0's stop code or value."""
    from jax.experimental import multihost_utils

    codes = ("", "done", "max_queries", "budget", "patience")

    def agree(value):
        if isinstance(value, str):
            i = multihost_utils.broadcast_one_to_all(np.asarray(codes.index(value), np.int32))
            return codes[int(i)]
        return float(multihost_utils.broadcast_one_to_all(np.asarray(value, np.float64)))

    return agree


def schedule_config(par) -> dict | None:
    """``{variable, knots, fields}`` of a scheduled parameterization (None: constant)."""
    if not par.scheduled:
        return None
    s = par.schedule
    return {"variable": s.variable, "knots": list(s.knots), "fields": list(s.fields)}


