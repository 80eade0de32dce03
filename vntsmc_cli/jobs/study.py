"""A batched uncertainty study: several controllers over the same realizations.

:func:`run_study` runs every controller over realizations ``0 .. N-1`` of one seed in
fixed-size chunks of the batch (one compiled program, no recompiles; progress after
each chunk).  Each chunk is one global batch sharded over every device of the run
(all processes' after :func:`vntsmc_jax.distributed.initialize`): each process draws
and simulates only its own rows (:func:`vntsmc_jax.distributed.sample_global`), the
streamed metrics are gathered, and process 0 keeps them, saves the chunk to the
checkpoint (:class:`~vntsmc_cli.jobs.study_store.StudyStore`) and, at the end, writes
``metrics.npz`` (``"<controller>/<metric>"`` arrays, one row per realization),
``summary.json`` and the figures (:func:`save_study`).  Decimated trajectories of the
first ``band_subset`` realizations give the percentile bands over time.  Memory per
process is one chunk plus the metrics rows.

Chunk ``j`` holds realizations ``j·chunk ..``; it is padded to a multiple of the device
count with the realizations that follow (simulated, then dropped), so the chunks, and
realization ``i``, do not depend on the number of processes or devices.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import vntsmc_jax as vj
from vntsmc_jax import batch_mesh, padded_size, summarize
from vntsmc_jax.distributed import gather, process_info, sample_global
from vntsmc_jax.io import atomic_write_bytes, atomic_write_npz, dumps

from .outdir import refuse_finished
from .scenario_defaults import study_defaults
from .specs import STUDY_FINISHED, StudySpec, flag
from .study_store import StudyStore, free_disk, npz_bytes

__all__ = ["StudyResult", "StudySize", "StudySpec", "available_memory", "run_study",
           "save_study", "study_config", "study_job", "study_size"]

D = StudySpec()


class StudyResult(NamedTuple):
    metrics: dict  # controller -> {metric: (B, ...) ndarray}
    summary: dict  # controller -> summarize(...)
    bands: dict  # controller -> {"t": (T,), "abs_error": (S, T, n), "u": (S, T, n), ...}
    #              (empty without bands)
    wall_time: float  # s
    info: dict


def study_config(scenario, controllers: dict, uncertainty, *, num: int, seed: int,
                 horizon: float, config, chunk: int, band_subset: int,
                 band_every: int) -> dict:
    """What defines a study's results (the checkpoint manifest; JSON-able).

    >>> sc = vj.get_scenario("arm")
    >>> c = study_config(sc, {"NTSMC2": sc.gains["NTSMC2"]}, vj.default_uncertainty(sc),
    ...                  num=8, seed=0, horizon=0.05, config=vj.MetricsConfig(0.01), chunk=4,
    ...                  band_subset=2, band_every=10)
    >>> sorted(c["controllers"]), c["seed"], c["chunk"]
    (['NTSMC2'], 0, 4)
    """
    return {"scenario": scenario.name,
            "controllers": {k: vj.gains_to_dict(g) for k, g in controllers.items()},
            "uncertainty": repr(uncertainty), "seed": int(seed), "realizations": int(num),
            "horizon": float(horizon), "settle_time": float(config.settle_time),
            "tolerance": float(config.tolerance), "chunk": int(chunk),
            "band_subset": int(band_subset), "band_every": int(band_every),
            "metrics": list(vj.Metrics._fields)}


class StudySize(NamedTuple):
    """What a study writes and holds, in bytes (:func:`study_size`)."""

    row_bytes: int  # one realization's metric row, all controllers
    checkpoint: int  # the checkpoint parts: every chunk of rows, and the bands
    metrics_npz: int  # metrics.npz: every row of every controller
    memory: int  # held by process 0 at the end: every row and band, and the last join's copy


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    raise AssertionError  # unreachable


def _specs(tree) -> dict:
    """``{name: (shape, dtype)}`` of a 1-row batch of abstract arrays, the row axis ``None``
    (``"t"``, the bands' time axis, is no row)."""
    return {k: (tuple(v.shape) if k == "t" else (None, *v.shape[1:]), v.dtype)
            for k, v in tree.items()}


def study_size(scenario, loops: dict, controllers: dict, uncertainty, *, num: int,
               config, chunk: int, band_subset: int) -> StudySize:
    """The bytes a study writes and holds, from the shapes of its outputs (nothing runs).

    ``loops`` maps each controller name to its ``(loop, bands_loop)``.  A metric row is
    traced abstractly (:func:`jax.eval_shape`, once per loop); the bands' shapes follow from
    the bands loop; the files' sizes are those :func:`~vntsmc_cli.jobs.study_store.npz_bytes`
    measures.  ``memory`` counts what process 0 holds once the last controller's chunks are
    joined: every metric row and band, and the last controller's rows twice.
    """
    real1 = jax.eval_shape(lambda k: vj.sample_realizations(uncertainty, k, 1, scenario),
                           jax.random.key(0))
    chunk = max(1, min(int(chunk), num))
    subset = max(0, min(band_subset, num))
    full, rest = divmod(num, chunk)
    row_bytes = checkpoint = memory = largest = 0
    every_row, traced = {}, {}
    for name, gains in controllers.items():
        loop, bands_loop = loops[name]
        if id(loop) not in traced:  # gains sharing a loop share its metrics' shapes
            m = jax.eval_shape(lambda g, r, loop=loop: vj.batch_metrics(loop, g, r, config),
                               gains, real1)
            traced[id(loop)] = _specs(m._asdict())
        spec = traced[id(loop)]
        every_row.update({f"{name}/{k}": v for k, v in spec.items()})
        row = sum(math.prod(shape[1:]) * np.dtype(dt).itemsize for shape, dt in spec.values())
        row_bytes += row
        largest = max(largest, row * num)
        checkpoint += full * npz_bytes(spec, chunk) + (npz_bytes(spec, rest) if rest else 0)
        if subset:
            bspec = _bands_spec(bands_loop, scenario.plant.n)
            checkpoint += npz_bytes(bspec, subset)
            memory += sum(math.prod(subset if d is None else d for d in shape)
                          * np.dtype(dt).itemsize for shape, dt in bspec.values())
    memory += row_bytes * num + largest
    return StudySize(row_bytes, checkpoint, npz_bytes(every_row, num), memory)


def available_memory() -> int | None:
    """Bytes of memory this process can still take: ``MemAvailable`` of ``/proc/meminfo``
    (Linux), else the physical memory (``os.sysconf``); ``None`` if neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _check_fits(size: StudySize, *, num: int, controllers: int, out, saved: int = 0) -> None:
    """Refuse (``ValueError``, with the figures) a study whose outputs cannot fit on the
    disk of ``out`` (``None``: nothing is written) or whose rows cannot fit in memory."""
    what = (f"{num} realizations x {controllers} controller(s), about "
            f"{_fmt_bytes(size.row_bytes / max(controllers, 1))} of metrics per realization "
            f"and controller")
    problems = []
    if out is not None:
        need = max(0, size.checkpoint - saved) + size.metrics_npz
        free = free_disk(out)
        if need > free:
            problems.append(
                f"about {_fmt_bytes(need)} on disk (the checkpoint's chunks, "
                f"{_fmt_bytes(size.checkpoint)}{', partly saved' if saved else ''}, kept until "
                f"metrics.npz, {_fmt_bytes(size.metrics_npz)}, is written), but {out} has "
                f"{_fmt_bytes(free)} free")
    avail = available_memory()
    if avail is not None and size.memory > avail:
        problems.append(f"about {_fmt_bytes(size.memory)} of memory for the final join of the "
                        f"rows, but {_fmt_bytes(avail)} is available")
    if problems:
        raise ValueError(f"--realizations {num} is too many for this machine ({what}): it "
                         f"needs {'; and '.join(problems)}")


def _every(num_steps: int, band_every: int) -> int:
    """The largest decimation ``<= band_every`` that divides the number of samples."""
    return max(d for d in range(1, max(1, band_every) + 1) if num_steps % d == 0)


def _bands_of(loop, gains, real):
    tr = vj.batch_trajectories(loop, gains, real)
    # recorded x1 is the measurement (the true state without noise)
    return {"t": tr.t[0], "abs_error": abs(tr.x1 - tr.x1d), "u": tr.u, "diverged": tr.diverged}


def _bands_spec(bands_loop, n: int) -> dict:
    """The row shapes of :func:`_bands_of` (as :func:`_specs` gives them), without tracing
    the loop: ``t`` is the recorded time axis; ``abs_error`` and ``u`` have a row, time
    and degree-of-freedom axes; ``diverged`` one flag per row."""
    steps = bands_loop.num_steps // bands_loop.record_every
    real = jnp.asarray(0.0).dtype
    return {"t": ((steps,), real), "abs_error": ((None, steps, n), real),
            "u": ((None, steps, n), real), "diverged": ((None,), np.dtype(bool))}


def _resume_plan(store, study: dict, resume: bool, info, check=None) -> set[str]:
    """Process 0 runs ``check`` (which raises ``ValueError`` to refuse the study) and opens
    the checkpoint; every process learns which parts are done, or the refusal."""
    error, done = "", set()
    if info.is_main:
        try:
            if check is not None:
                check()
            if store is not None:
                done = store.open(study, resume=resume)
        except ValueError as exc:
            error = str(exc)
    if info.count == 1:
        if error:
            raise ValueError(error)
        return done
    from jax.experimental import multihost_utils

    names = sorted(done)
    payload = json.dumps({"error": error, "done": names}).encode()
    size = multihost_utils.broadcast_one_to_all(np.asarray(len(payload), np.int64))
    buf = np.zeros(int(size), np.uint8)
    if info.is_main:
        buf[:] = np.frombuffer(payload, np.uint8)
    plan = json.loads(bytes(multihost_utils.broadcast_one_to_all(buf)).decode())
    if plan["error"]:
        raise ValueError(plan["error"] if info.is_main else
                         f"process 0 refused the checkpoint: {plan['error']}")
    return set(plan["done"])


def run_study(scenario, controllers: dict, uncertainty, *, num: int = D.realizations,
              seed: int = D.seed, horizon: float = 4.0,
              config: vj.MetricsConfig = vj.MetricsConfig(), chunk: int = D.chunk,
              band_subset: int = D.bands, band_every: int = 10,
              progress: Callable[[str], None] | None = print, mesh=None,
              checkpoint=None, resume: bool = False) -> StudyResult | None:
    """Run every controller (``{name: gains}``) over realizations ``0 .. num-1``.

    Args:
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario`.
        controllers: ``{name: gains pytree}``.
        uncertainty: an :class:`~vntsmc_jax.uncertainty.Uncertainty`.
        num, seed: batch size and PRNG seed (same seed, same realizations and results).
        horizon: seconds.
        config: metrics settings.
        chunk: realizations per compiled call (padded to the device count).
        band_subset, band_every: realizations and decimation of the recorded trajectories
            (``band_subset=0``: no bands and no band figures).
        progress: called with a line of text after each chunk (``None``: silent).
        mesh: the batch mesh (default every device of every process).
        checkpoint: output directory whose ``checkpoint/`` keeps finished chunks
            (``None``: keep nothing).
        resume: continue the checkpointed study of the same configuration.

    Returns:
        The :class:`StudyResult` on process 0, ``None`` on the others.

    Raises:
        ValueError: for a horizon that is not a finite number > 0; before anything runs,
            for a study whose outputs would not fit on the disk of ``checkpoint`` (its
            chunks and ``metrics.npz``) or whose metric rows would not fit in process 0's
            memory at the end (the message gives the estimated and available bytes).
    """
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a finite number of seconds > 0, got {horizon:g}")
    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    info = process_info()
    mesh = batch_mesh(mesh)
    chunk = max(1, min(int(chunk), num))
    padded = padded_size(chunk, mesh)
    subset = max(0, min(band_subset, num))
    study = study_config(scenario, controllers, uncertainty, num=num, seed=seed,
                         horizon=horizon, config=config, chunk=chunk,
                         band_subset=band_subset, band_every=band_every)
    store = StudyStore(checkpoint) if checkpoint is not None else None
    noise = uncertainty.has_measurement_noise
    loops, by_name = {}, {}
    for name, gains in controllers.items():
        kind = type(gains).__name__
        if kind not in loops:  # one loop per law: gains of the same kind never recompile
            loop = vj.study_loop(scenario, gains, horizon=horizon, measurement_noise=noise)
            every = _every(loop.num_steps, band_every)
            loops[kind] = (loop, vj.study_loop(scenario, gains, horizon=horizon,
                                               measurement_noise=noise, record_every=every))
        by_name[name] = loops[kind]
        by_name[name][0].check_inputs(gains, scenario.x0)
    size = study_size(scenario, by_name, controllers, uncertainty, num=num, config=config,
                      chunk=chunk, band_subset=band_subset)

    def fits():
        saved = store.saved_bytes() if store is not None and resume else 0
        _check_fits(size, num=num, controllers=len(controllers), out=checkpoint, saved=saved)

    done = _resume_plan(store, study, resume, info, check=fits)
    say(f"outputs: metrics.npz about {_fmt_bytes(size.metrics_npz)}"
        + (f", checkpoint about {_fmt_bytes(size.checkpoint)} while it runs"
           if store is not None else "")
        + f"; about {_fmt_bytes(size.memory)} in memory at the end")
    if done:
        say(f"resuming: {len(done)} finished part(s) in {store.dir}")
    key = jax.random.key(seed)
    # forward only: a gain schedule is evaluated once per sample for the whole batch
    metrics_fn = jax.jit(partial(vj.batch_metrics, shared_gains=True), static_argnums=(0, 3))
    bands_fn = jax.jit(_bands_of, static_argnums=0)
    out_metrics, out_summary, out_bands = {}, {}, {}
    for ci, (name, gains) in enumerate(controllers.items()):
        loop, bands_loop = by_name[name]
        parts, t0 = [], time.perf_counter()
        for j, start in enumerate(range(0, num, chunk)):
            part, valid = f"c{ci:02d}_chunk{j:07d}", min(chunk, num - start)
            if part in done:
                if info.is_main:
                    parts.append(store.load(part))
                continue
            real = sample_global(uncertainty, key, padded, scenario, start=start, mesh=mesh)
            m = gather(metrics_fn(loop, gains, real, config))
            if info.is_main:
                rows = {k: v[:valid] for k, v in m._asdict().items()}
                if store is not None:
                    store.save(part, rows)
                parts.append(rows)
            say(f"  {name}: {start + valid}/{num} realizations, "
                f"{time.perf_counter() - t0:.1f} s")
        part = f"c{ci:02d}_bands"
        if not subset:
            bands = None
        elif part in done:
            bands = store.load(part) if info.is_main else None
        else:
            sub = sample_global(uncertainty, key, padded_size(subset, mesh), scenario,
                                mesh=mesh)
            bands = gather(bands_fn(bands_loop, gains, sub))
            bands = {k: v if k == "t" else v[:subset] for k, v in bands.items()}
            if info.is_main and store is not None:
                store.save(part, bands)
        if info.is_main:
            m = {k: np.concatenate([p[k] for p in parts], axis=0) for k in parts[0]}
            out_metrics[name] = m
            out_summary[name] = summarize(vj.Metrics(**m), scenario.lost_threshold())
            if bands is not None:
                out_bands[name] = bands
            s = out_summary[name]
            lost = "" if "lost" not in s else f", lost tracking {s['lost']}"
            say(f"{name}: done in {time.perf_counter() - t0:.1f} s, diverged "
                f"{s['diverged']}/{s['realizations']}{lost}")
        else:
            say(f"{name}: done in {time.perf_counter() - t0:.1f} s")
    if not info.is_main:
        return None
    study_info = {"scenario": scenario.name, "realizations": num, "seed": seed,
                  "horizon": horizon, "settle_time": config.settle_time,
                  "tolerance": config.tolerance, "devices": mesh.size,
                  "processes": info.count, "chunk": chunk, "resumed_parts": len(done),
                  "uncertainty": repr(uncertainty)}
    return StudyResult(out_metrics, out_summary, out_bands, time.perf_counter() - t_start,
                       study_info)


def save_study(result: StudyResult, out_dir) -> list[Path]:
    """Write ``metrics.npz``, ``summary.json`` and the figures; returns the paths."""
    from .study_plots import plot_bands, plot_metric_boxes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {f"{c}/{k}": v for c, ms in result.metrics.items() for k, v in ms.items()}
    paths = [out / "metrics.npz", out / "summary.json"]
    atomic_write_npz(paths[0], arrays)
    doc = {"info": result.info, "wall_time_s": result.wall_time, "controllers": result.summary}
    atomic_write_bytes(paths[1], (dumps(doc, indent=2) + "\n").encode())
    if result.bands:
        paths += plot_bands(result.bands, out, result.info)
    paths.append(plot_metric_boxes(result.metrics, out / "metrics_boxplots.png", result.info))
    return paths


def study_job(spec: StudySpec | None = None, /, label: str = "", **fields) -> int:
    """Run the whole job: the study of ``spec`` (default ``StudySpec()``, with ``fields``
    replaced), its files and figures in ``spec.out``, progress lines prefixed by ``label``.

    Every controller (``controllers``, the gains files of ``gains``; neither: every
    controller of the scenario) over ``realizations`` of the scenario's default uncertainty
    model or the one of ``config``; the horizon and settle time default to the scenario's
    study defaults (a horizon given without a settle time: settle at half of it).  A folder
    that holds a finished study (:data:`~.specs.STUDY_FINISHED`) is refused before any work
    unless ``overwrite``; ``resume`` continues an unfinished one from its checkpoint.

    Returns:
        The exit status (0).
    """
    spec = replace(spec or D, **fields)
    spec.check()
    refuse_finished(spec.out, markers=STUDY_FINISHED, command="vntsmc study",
                    overwrite=spec.overwrite)
    sc = vj.get_scenario(spec.plant)
    default_horizon, default_settle = study_defaults(sc)
    horizon = default_horizon if spec.horizon is None else spec.horizon
    if round(horizon / sc.sampling_period) < 1:
        raise ValueError(f"{flag('horizon')} must be at least one sampling period of "
                         f"{spec.plant} ({sc.sampling_period:g} s), got {horizon:g}")
    settle = spec.settle_time
    if settle is None:
        settle = default_settle if horizon == default_horizon else horizon / 2
    unc = (vj.load_uncertainty(spec.config, sc) if spec.config else vj.default_uncertainty(sc))
    controllers = {}
    for name in spec.controllers or ([] if spec.gains else list(sc.gains)):
        controllers[name] = sc.resolve_gains(name)
    for path in spec.gains:
        controllers[Path(path).stem] = vj.load_gains(path, n=sc.plant.n)

    def say(line: str) -> None:
        print(f"{label}{line}", flush=True)

    say(f"study: {spec.plant}, {spec.realizations} realizations x {len(controllers)} "
        f"controllers, {horizon:g} s, seed {spec.seed}, {jax.device_count()} device(s) on "
        f"{jax.process_count()} process(es)"
        + ("" if jax.process_index() == 0 else "; process 0 writes the outputs"))
    res = run_study(sc, controllers, unc, num=spec.realizations, seed=spec.seed,
                    horizon=horizon, config=vj.MetricsConfig(settle, spec.tolerance),
                    chunk=spec.chunk, band_subset=spec.bands, progress=say,
                    checkpoint=spec.out, resume=spec.resume)
    if res is None:  # not process 0
        say("done")
        return 0
    paths = save_study(res, spec.out)
    StudyStore(spec.out).remove()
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
