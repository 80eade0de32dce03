"""``vntsmc tune``: tune, baseline, validate, report; the job over :mod:`tuning`'s parts.

:class:`TuneSpec` holds every option of the job with its default, once; the command line
(:mod:`vntsmc_cli.tune`) fills it from its flags, and :func:`run_tuning` runs it.  The
parts (config, problem, shared start, methods, scores) are :mod:`tuning.run`'s; this job
puts them in stages, prints progress and writes ``tuned_gains.json``, ``gains_<method>.json``,
``constant_gains.json``, ``summary.json``, ``report.md`` and the figures.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import resource
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from tuning.driver import COMPILE_EVENTS, GRAD_COST
from tuning.parameterization import to_raw
from tuning.problem import take
from tuning.run import (
    check_budget,
    horizon_check,
    resolve_methods,
    run_methods,
    schedule_config,
    score,
    setup,
    widen,
)
from tuning.scores import rollouts, trajectories
from vntsmc_jax import ScheduledGains, is_scheduled, program_key, save_gains, study_loop
from vntsmc_jax.io import atomic_write_text, dumps
from vntsmc_jax.uncertainty import nominal_realizations

from . import robust_report
from .outdir import refuse_finished
from .report import initial_label, plot_progress, write_figures, write_report
from .schedule_report import plot_schedules
from .specs import (
    DEFAULT_BUDGET_EVALS,
    DEFAULT_FORM,
    DEFAULT_SCHEDULE,
    FORMS,
    TUNE_FINISHED,
    TuneSpec,
    flag,
)

__all__ = ["TuneSpec", "run_tuning", "say"]

#: Lines of progress, flushed (a log file shows them as they come).
say = partial(print, flush=True)


class _Phases:
    """Wall seconds of the job's phases (``with phases("name"): ...``, summed per name) and
    the seconds JAX spent compiling meanwhile (:data:`COMPILE_EVENTS`), for ``summary.json``.

    The current phase is kept per thread, so phases that run at once in threads of the
    job (:func:`_concurrently`) each get their own seconds and compile time (compile events
    fire in the thread that compiles)."""

    def __init__(self):
        self.seconds: dict = {}
        self.compile: dict = {}
        self._local = threading.local()
        self._lock = threading.Lock()

    @property
    def _current(self) -> str:
        return getattr(self._local, "name", "other")

    def _add(self, table: dict, name: str, value: float) -> None:
        with self._lock:
            table[name] = table.get(name, 0.0) + value

    def _listen(self, event: str, duration: float, **kwargs) -> None:
        if event in COMPILE_EVENTS:
            self._add(self.compile, self._current, duration)

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def __exit__(self, *exc):
        with contextlib.suppress(Exception):  # older JAX has no unregister
            jax.monitoring.unregister_event_duration_listener(self._listen)

    @contextlib.contextmanager
    def __call__(self, name: str):
        outer, self._local.name = self._current, name
        t = time.perf_counter()
        try:
            yield
        finally:
            self._add(self.seconds, name, time.perf_counter() - t)
            self._local.name = outer

    def run(self, name: str, fn, *args):
        """``fn(*args)`` inside phase ``name`` (for a thread of :func:`_concurrently`)."""
        with self(name):
            return fn(*args)


_FIRST = {"figures": 0, "final_attack": 1}


def _concurrently(phases: _Phases, tasks: dict) -> dict:
    """Run ``{key: (phase, fn, *args)}`` in threads, at most one per core, and return
    ``{key: result}`` (an exception is raised here, in the job's thread).

    The work after the search (scoring the presets, the horizon check, the final attack
    and the figures' simulations) is mostly compiling separate programs; XLA compiles on
    one core and releases Python's lock meanwhile, so on two cores two compiles run at
    once.  Every task computes what it would compute alone (no shared state, its own
    seeds), so the results do not depend on the order the threads run in."""
    workers = max(1, min(len(tasks), os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="vntsmc-tune") as pool:
        futures = {k: pool.submit(phases.run, *task) for k, task in tasks.items()}
        return {k: f.result() for k, f in futures.items()}


def run_tuning(spec: TuneSpec | None = None, /, **fields) -> dict:
    """Run the whole job: every chosen method from one shared start, the best gains out.

    ``spec``: a :class:`TuneSpec` (default ``TuneSpec()``), with ``fields`` replaced
    (``run_tuning(out="x", seed=1)``).

    ``form`` says what is tuned: ``"constant"`` gains, a gain ``"schedule"`` (``schedule``,
    see :func:`tuning.run.setup`; default :data:`~.specs.DEFAULT_SCHEDULE`), or ``"both"`` (default
    :data:`~.specs.DEFAULT_FORM`; ``None``: ``"schedule"`` when ``schedule`` is given, else the
    default): constant gains first, then a schedule from the tuned constant gains (zero
    schedule weights: the same controller), keeping the lower validation objective; the
    constant gains are always written too (``constant_gains.json``).

    Stages: (0) the boundary layer ς is widened by forward simulations (the paper's
    ς = 0.001 loop chatters and its gradient overflows), the start of the first stage;
    (1) each method (``"auto"``: :data:`~tuning.run.AUTO_METHODS`, on a schedule
    :data:`~tuning.run.AUTO_SCHEDULE_METHODS`; the schedule stage's are ``schedule_method``
    when given) searches for its share of the budget through the one batched evaluator,
    decisions on the validation set only; (2) every method's best gains and the
    scenario's presets are scored once on the test and stress sets.

    Budget: ``budget_evals`` evaluation units for the whole job (default
    :data:`~.specs.DEFAULT_BUDGET_EVALS`; deterministic, so the same command and seed give the same
    ``tuned_gains.json`` on the same machine and software, whatever its speed or load),
    shared by the stages (``constant_share``, default :data:`~.specs.CONSTANT_SHARE`, to the
    constant stage of ``"both"``) and
    equally by the methods of a stage; or ``budget_seconds`` of search (not reproducible
    across machines or loads; for equal-time comparisons).  Compilation, the ς widening,
    validation, test and figures come on top.

    Writes ``tuned_gains.json`` (the lowest validation objective of the run, whichever
    method found it), ``gains_<method>.json``, ``summary.json`` (``best_method``, every
    method's train, validation, test and stress figures with diverged, lost and failed
    counts, the stop rule, the tracking before and after the training horizon),
    ``report.md`` and figures.

    ``distributed`` (``vntsmc tune --distributed``, after ``jax.distributed.initialize``):
    the training set is one global batch over every process's devices; every process runs
    the same methods and takes process 0's stop decisions and validation objectives
    (``agree`` of :func:`~tuning.driver.run_method`), and only process 0 writes files and
    shows progress.  Returns the summary on every process.
    """
    spec = replace(spec or TuneSpec(), **fields)
    spec.check()
    refuse_finished(spec.out, markers=TUNE_FINISHED, command="vntsmc tune",
                    overwrite=spec.overwrite)
    config, controller, init, method = spec.config, spec.controller, spec.init, spec.method
    train, validate, test, stress = spec.train, spec.validate, spec.test, spec.stress
    budget_evals, budget_seconds = spec.budget_evals, spec.budget_seconds
    seed, resume = spec.seed, spec.resume
    plant, stress_factor = spec.plant, spec.stress_factor
    progress, figures = spec.progress, spec.figures
    schedule, form, distributed = spec.schedule, spec.form, spec.distributed
    t_start = time.time()
    cpu_start = time.process_time()
    out = Path(spec.out)
    form = form or ("schedule" if schedule is not None else DEFAULT_FORM)
    if form not in FORMS:
        raise ValueError(f"--form must be one of {', '.join(FORMS)}, got {form!r}")
    if form == "constant" and schedule is not None:
        raise ValueError("--schedule K tunes a schedule: use --form schedule or both")
    if form != "constant" and schedule is None:
        schedule = dict(DEFAULT_SCHEDULE)
    check_budget(budget_evals, budget_seconds, name=flag)
    robust_report.check(spec)
    if budget_evals is None and budget_seconds is None:
        budget_evals = DEFAULT_BUDGET_EVALS
    if resume and not any(out.glob("checkpoint_*.json")):
        raise FileNotFoundError(f"--resume: no checkpoint_<method>.json in {out}")
    stages = {"constant": ("constant",), "schedule": ("schedule",),
              "both": ("constant", "schedule")}[form]
    stage_methods = {stage: resolve_methods(  # unknown names refused before any work
        (spec.schedule_method or method) if stage == "schedule" else method,
        scheduled=stage == "schedule") for stage in stages}
    share_c = spec.constant_share
    shares = ({"constant": share_c, "schedule": 1 - share_c} if form == "both"
              else {stages[0]: 1.0})
    main = jax.process_index() == 0
    progress = progress and main
    out.mkdir(parents=True, exist_ok=True)
    common = dict(config=config, controller=controller, train=train, validate=validate,
                  test=test, stress=stress, seed=seed, plant=plant,
                  stress_factor=stress_factor, distributed=distributed, name=flag,
                  train_scale=spec.train_scale,
                  candidate_devices=None if distributed else jax.local_devices())
    rows, results, jobs, stage_of = {}, {}, {}, {}
    phases = _Phases().__enter__()  # left (unregistered) once the summary is made
    scores, widen_wall, budgets = [], 0.0, {}
    theta_start = {}
    robust, plants = {}, ()
    constant_best = constant_gains = None
    for stage in stages:
        sched = schedule if stage == "schedule" else None
        with phases("setup"):
            job = setup(init=init, schedule=sched, **common)
        jobs[stage] = job
        ev = job["evaluator"]
        if constant_gains is None:
            with phases("widening"):
                theta0, scores, widen_wall = widen(job, out=out, resume=resume,
                                                   log=say if progress else None)
        else:  # the schedule starts at the tuned constant gains (zero weights)
            theta0 = ev.flatten(to_raw(job["par"], constant_gains))
        theta_start[stage] = theta0
        names = stage_methods[stage]
        share = shares[stage] / len(names)
        be = None if budget_evals is None else float(budget_evals) * share
        bs = None if budget_seconds is None else float(budget_seconds) * share
        budgets[stage] = {"methods": list(names), "evals_per_method": be,
                          "seconds_per_method": bs}
        prefix = f"{stage}:" if form == "both" else ""
        with phases(f"search:{stage}"):
            if spec.robust:  # counterexample-guided rounds (plants carry to the next stage)
                r, res, robust[stage] = robust_report.run_stage(
                    spec, job, names, theta0, budget_evals=be * len(names), prefix=prefix,
                    progress=progress, log=say if progress else None, extra=plants)
                plants = tuple(robust[stage]["plants"])
            else:
                r, res = run_methods(job, names, theta0, budget=bs, budget_evals=be,
                                     seed=seed, out=out, resume=resume, progress=progress,
                                     prefix=prefix, log=say if progress else None)
        rows.update(r)
        results.update(res)
        stage_of.update({k: stage for k in r})
        if stage == "constant":
            constant_best = _best(rows, r)
            constant_gains = ev.gains(results[constant_best].theta)
        if any(x.interrupted for x in res.values()):
            break
    first = jobs[stages[0]]
    sc, splits = first["scenario"], first["splits"]
    for name, res in results.items():
        if main:
            save_gains(jobs[stage_of[name]]["evaluator"].gains(res.theta),
                       out / f"gains_{_file_label(name)}.json")
    best = _best(rows, stage_of)
    best_job = jobs[stage_of[best]]
    best_gains = best_job["evaluator"].gains(results[best].theta)
    if main:
        save_gains(best_gains, out / "tuned_gains.json")
    if constant_gains is not None and main:
        save_gains(constant_gains, out / "constant_gains.json")
    interrupted = any(r.interrupted for r in results.values())
    final_on = bool(spec.final_attack_evals) and not interrupted
    draw = figures and not interrupted and main
    if progress:
        say("scoring the scenario's presets on the test and stress sets"
            + (", the horizon check" if not interrupted else "")
            + (f", the final attack on the shipped gains ({spec.final_attack_evals:.0f} "
               f"evaluations at scale {stress_factor:g})" if final_on else "")
            + (" and the figures' runs" if draw else "") + " ...")
    cached = _ScoreCache(first["problem"], splits)
    tasks = {f"{name} (preset)": ("presets", cached.score, g) for name, g in sc.gains.items()}
    tasks["widened start"] = ("presets", cached.score,
                              first["evaluator"].gains(theta_start[stages[0]]))
    if not interrupted:
        tasks["final_attack"] = ("final_attack", robust_report.final_check, spec, best_job,
                                 best_gains)
        # the recorded runs of the figures, the whole test set among them: the horizon
        # check's two windows come from the tuned gains' run (drawn or not)
        tasks["figures"] = ("figures", *_figure_run(best_job, best_gains))
    # the longest first (two threads on two cores), the presets' order kept
    tasks = dict(sorted(tasks.items(), key=lambda kv: _FIRST.get(kv[1][0], len(_FIRST))))
    with phases("after_search"):
        done = _concurrently(phases, tasks)
    presets = {k: done[k] for k in tasks if tasks[k][0] == "presets"}
    final, check = done.get("final_attack"), None
    if "figures" in done:
        with phases("horizon_check"):
            check = horizon_check(best_job, best_gains, "test",
                                  recorded=_test_rows(done["figures"][1]))
    kind = first["par"].kind
    if draw:
        if progress:
            say("figures ...")
        with phases("figures"):
            plot_progress(out / "progress.png", {k: r.history for k, r in results.items()},
                          title=f"{plant} {kind}: best validation objective vs search",
                          x="evaluations" if budget_evals is not None else "seconds")
            runs = _figure_parts(done["figures"])
            write_figures(out, nominal_before=runs["nominal_before"],
                          nominal_after=runs["nominal_after"],
                          bands={"initial gains": runs["bands_before"],
                                 "tuned": runs["bands_after"]},
                          scenario=sc, initial=initial_label(plant, init))
            if best_job["par"].scheduled:
                pb = best_job["problem"]
                plot_schedules(best_gains,
                               references={"start": best_job["evaluator"].gains(
                                   theta_start[stage_of[best]]).base},
                               horizon=pb.eval_loop.num_steps * sc.sampling_period,
                               labels=sc.dof_labels(), path=out / "schedules.png",
                               title=f"{plant} {kind}: tuned schedules ({best})")
    wall = time.time() - t_start
    phases.__exit__()
    timings = _timings(phases, results, stage_of, jobs, wall)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    pb = first["problem"]
    summary = {
        "best_method": best, "best_gains_file": "tuned_gains.json",
        "best_form": stage_of[best],
        "constant_gains_file": None if constant_best is None else "constant_gains.json",
        "constant_best_method": constant_best, "methods": rows,
        "presets": presets, "interrupted": interrupted, "horizon_check": check,
        "config": {"plant": plant, "controller": controller, "train": train,
                   "validate": validate, "test": test, "stress": stress, "seed": seed,
                   "stress_factor": stress_factor, "train_scale": spec.train_scale,
                   "tuning_config": first["cfg"] or None,
                   "form": form,
                   "methods": list(rows), "budget": budgets,
                   **({"constant_share": shares["constant"]} if form == "both" else {}),
                   "budget_evals": budget_evals, "budget_seconds": budget_seconds,
                   "grad_cost": GRAD_COST, "reproducible": budget_seconds is None,
                   "lost_error": pb.weights.lost_error,
                   "processes": jax.process_count(), "devices": jax.device_count(),
                   "train_horizon": pb.train_loop.num_steps * sc.sampling_period,
                   "validate_horizon": pb.eval_loop.num_steps * sc.sampling_period,
                   **({"schedule": schedule_config(jobs["schedule"]["par"])}
                      if "schedule" in jobs else {})},
        "widening": {"wall_seconds": widen_wall,
                     "scores": [{"varsigma_factor": f, "train_objective": v}
                                for f, v in scores]},
        "robust": ({"scale": robust_report.options(spec).scale, "stages": robust}
                   if spec.robust else None),
        "final_attack": final,
        "wall_seconds": wall, "cpu_seconds": time.process_time() - cpu_start,
        "peak_rss_mb": peak, "timings": timings,
    }
    if not main:
        return summary
    (out / "summary.json").write_text(dumps(summary, strict=False, indent=1))
    write_report(out / "report.md", summary, initial=first["g0"], tuned=best_gains)
    robust_report.append_report(out / "report.md", summary)
    if progress:
        b = rows[best]
        say(f"best validation objective: {best} ({b['validation']:.4g}); "
              f"test {b['test_objective']:.4g} (failed {b['test_failed']}/{test}: "
              f"{b['test_diverged']} diverged, {b['test_lost']} lost), stress "
              f"{b['stress_objective']:.4g} (failed {b['stress_failed']}/{stress})")
        if check and check.get("ratio") is not None:
            say("test tracking MSE after / before the training horizon: "
                  + ", ".join(f"{x:.3g}" for x in check["ratio"]))
        for line in robust_report.say_lines(summary):
            say(line)
        say(f"wrote {out}/tuned_gains.json, summary.json, report.md, figures")
        say(f"total wall time {wall:.0f} s, peak RSS {peak:.0f} MB")
    return summary


class _ScoreCache:
    """:func:`~tuning.run.score` of gains that do not depend on the search (the scenario's
    presets, the widened start), kept as small JSON files in the ``scores`` folder of the
    persistent compilation cache directory, so a job scores each at most once per key.

    The key covers everything the scores depend on: the problem's program parts
    (:func:`~tuning.programs.problem_parts`: scenario, objective weights, horizons,
    measurement stage), the gains and the validation, test and stress realizations by
    value (so the uncertainty model, seed, sizes and stress factor), the source of
    ``vntsmc_jax`` and ``tuning``, and the JAX version, backend and device count.  No
    cache where the job has no persistent compilation cache (library use, tests), where
    ``VNTSMC_EXPORT_CACHE=off``, for a problem whose code the key cannot cover (a user's
    own plant) and in a multi-process run.
    """

    FORMAT = 1

    def __init__(self, problem, splits):
        from tuning.programs import problem_parts
        from vntsmc_jax.export_cache import export_dir

        self.problem, self.splits = problem, splits
        self.root = None
        xla = jax.config.jax_compilation_cache_dir
        parts = problem_parts(problem)
        if xla and parts is not None and export_dir() is not None and jax.process_count() == 1:
            self.root = Path(xla) / "scores"
            self.parts = parts

    def _key(self, gains) -> str:
        import hashlib

        import jaxlib

        from vntsmc_jax.export_cache import fingerprint, source_hash

        sp = self.splits
        material = {"format": self.FORMAT, "parts": self.parts, "gains": fingerprint(gains),
                    "sets": fingerprint(jax.tree.map(_key_data, (sp.validate, sp.test,
                                                                  sp.stress))),
                    "source": source_hash(), "jax": jax.__version__,
                    "jaxlib": jaxlib.__version__, "backend": jax.default_backend(),
                    "devices": jax.device_count()}
        return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()

    def score(self, gains) -> dict:
        """``{set: metric_row}`` of ``gains`` on the validation, test and stress sets."""
        if self.root is None:
            return score(self.problem, gains, self.splits)
        path = self.root / f"{self._key(gains)}.json"
        try:
            row = json.loads(path.read_text())
            if isinstance(row, dict) and set(row) == {"validate", "test", "stress"}:
                return row
        except (OSError, ValueError):
            pass
        row = score(self.problem, gains, self.splits)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, dumps(row, strict=False))
        except OSError:  # a read-only cache: scored, not kept
            pass
        return json.loads(dumps(row, strict=False))  # the same numbers a cached run reads


def _key_data(leaf):
    """A leaf as plain numbers (a typed PRNG key as its key data) for a fingerprint."""
    if jax.dtypes.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
        return jax.random.key_data(leaf)
    return leaf


def _timings(phases: _Phases, results: dict, stage_of: dict, jobs: dict, wall: float) -> dict:
    """``summary.json``'s ``timings``: where the job's wall time went.

    Per stage: the searches' compile, search (evaluator + method) and validation seconds
    (the driver's clocks), the rest of the stage (scoring each method's result on the test
    and stress sets, the perturbation check), the training realization-steps simulated and
    their rate over search and validation seconds together.  Then the phases around the
    stages (setup, widening, presets, horizon check, final attack, figures; the presets,
    the final attack and the figures' recorded runs run at once, in
    ``after_search_seconds`` of wall time, each phase's own seconds counted in its thread,
    then the horizon check reads the tuned gains' recorded run and the figures are
    drawn), ``fixed_seconds`` (the wall
    time outside the searches and their validations: everything a smaller budget does not
    shrink) and its ``fixed_share``; ``compile_seconds``: JAX's tracing, lowering and XLA
    compile time in each phase (``jax.monitoring`` events)."""
    sec = phases.seconds
    stages, searched = {}, 0.0
    for stage in dict.fromkeys(stage_of.values()):
        rs = [r for k, r in results.items() if stage_of[k] == stage]
        pb = jobs[stage]["problem"]
        B = jax.tree_util.tree_leaves(pb.train)[0].shape[0]
        steps = sum(r.evaluations for r in rs) * B * pb.train_loop.num_steps
        search = sum(r.eval_seconds + r.method_seconds for r in rs)
        val = sum(r.validation_seconds for r in rs)
        driver = sum(r.wall_seconds for r in rs)
        searched += search + val
        stages[stage] = {
            "compile_seconds": sum(r.compile_seconds for r in rs),
            "search_seconds": search, "validation_seconds": val,
            "driver_wall_seconds": driver,
            "scoring_seconds": max(0.0, sec.get(f"search:{stage}", driver) - driver),
            "training_realization_steps": steps,
            "training_realization_steps_per_second": steps / (search + val)
            if search + val > 0 else None,
            "search_only_realization_steps_per_second": steps / search if search > 0 else None}
    fixed = max(0.0, wall - searched)
    return {"wall_seconds": wall, "stages": stages,
            **{f"{k}_seconds": sec.get(k, 0.0) for k in ("setup", "widening", "presets",
                                                           "horizon_check", "final_attack",
                                                           "figures", "after_search")},
            "fixed_seconds": fixed, "fixed_share": fixed / wall if wall > 0 else None,
            "compile_seconds": dict(phases.compile),
            "compile_seconds_total": sum(phases.compile.values())}


def _best(rows: dict, among) -> str:
    """The row of ``among`` with the lowest finite validation objective."""
    cand = {k: rows[k] for k in among}
    finite = {k: r for k, r in cand.items() if math.isfinite(r["validation"])}
    pool = finite or cand
    return min(pool, key=lambda k: pool[k]["validation"])


def _file_label(name: str) -> str:
    return name.replace(":", "_")


#: Test arms in the figures' bands (every 20th sample kept).
BAND_ARMS = 32


def _figure_run(job, tuned) -> tuple:
    """The simulations behind the before/after figures and the horizon check, as
    ``(fn, *args)``: the nominal arm and every test arm (the first :data:`BAND_ARMS` in the
    bands) under the initial and the tuned gains, every sample recorded; ``fn(*args)``
    returns the two recorded batches (row 0 the nominal arm, then the test set's rows).

    Few programs: the nominal arm joins the test arms' batch (its disturbance padded with
    zero-amplitude harmonics, its measurement noise zero: the same run), and the initial
    gains, when constant and the tuned ones a schedule of the same law, run as that schedule
    with zero weights (the same gains at every instant), so both gains share one recorded
    loop: one program where there were four."""
    sc, pb, splits = job["scenario"], job["problem"], job["splits"]
    g0 = _as_schedule_of(job["g0"], tuned)
    vh = pb.eval_loop.num_steps * sc.sampling_period
    noise = job["uncertainty"].has_measurement_noise
    batch = _with_nominal(take(nominal_realizations(sc, 1), 0), splits.test)
    loops = {key: study_loop(sc, g, horizon=vh, measurement_noise=noise)
             for key, g in ((program_key(g0), g0), (program_key(tuned), tuned))}
    if len(loops) == 1:
        both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), g0, tuned)
        return (_record_pair, next(iter(loops.values())), both, batch)
    return (_record_each, loops[program_key(g0)], g0, loops[program_key(tuned)], tuned, batch)


def _as_schedule_of(g0, tuned):
    """Constant ``g0`` as ``tuned``'s schedule with zero weights (``g0 · e⁰ = g0`` exactly),
    where that is the same law; else ``g0``."""
    if not is_scheduled(tuned) or is_scheduled(g0):
        return g0
    lifted = ScheduledGains(
        jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, jnp.asarray(b).dtype),
                               g0, tuned.base),
        {k: jnp.zeros_like(w) for k, w in tuned.weights.items()}, tuned.schedule)
    same = (program_key(lifted) == program_key(tuned) and
            jax.tree_util.tree_structure(lifted) == jax.tree_util.tree_structure(tuned))
    return lifted if same else g0


def _with_nominal(nominal, batch):
    """``nominal`` (one realization) as row 0 before ``batch``: leaves it lacks room for
    (its disturbance's empty harmonic axis) are padded with zeros (zero amplitude)."""
    def join(a, b):
        a = jnp.asarray(a) if not jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key) else a
        if a.shape != b.shape[1:]:
            a = jnp.pad(a, [(0, t - s) for s, t in zip(a.shape, b.shape[1:], strict=True)])
        return jnp.concatenate([a[None], b])
    return jax.tree_util.tree_map(join, nominal, batch)


def _record_pair(loop, both, batch):
    """Recorded runs of ``batch`` under the two stacked gains ``both``, in one program."""
    trj = jax.jit(jax.vmap(lambda g: rollouts(loop, g, batch)))(both)
    return [jax.tree_util.tree_map(lambda x, i=i: x[i], trj) for i in range(2)]


def _record_each(loop0, g0, loop1, g1, batch):
    return [trajectories(loop0, g0, batch), trajectories(loop1, g1, batch)]


def _test_rows(trj):
    """The test set's rows (row 0 is the nominal arm) of a recorded figures' batch: the
    fields the horizon check reads, on the host."""
    return SimpleNamespace(e=np.asarray(trj.e)[1:], diverged=np.asarray(trj.diverged)[1:])


def _figure_parts(runs, every: int = 20):
    """``{name: trajectory}`` of the write_figures' arguments from the two recorded runs."""
    out = {}
    for trj, when in zip(runs, ("before", "after"), strict=True):
        out[f"nominal_{when}"] = jax.tree_util.tree_map(lambda x: x[0], trj)
        out[f"bands_{when}"] = (jax.device_get(trj.t[0, ::every]),
                                jax.device_get(trj.e[1:1 + BAND_ARMS, ::every]))
    return out
