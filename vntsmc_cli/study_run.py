"""A batched uncertainty study: several controllers over the same realizations.

:func:`run_study` samples the realizations once, then for every controller runs the
jitted, sharded :func:`~vntsmc_jax.batch_metrics` in fixed-size chunks (no recompiles;
progress after each chunk) and records decimated trajectories of a small subset for the
percentile bands over time.  :func:`save_study` writes ``metrics.npz`` (``"<controller>/
<metric>"`` arrays, one row per realization), ``summary.json`` and the figures.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from ._batch import batch_metrics, batch_trajectories, study_loop
from ._metrics import MetricsConfig
from ._sharding import shard_batch, unpad
from ._summary import metrics_to_numpy, summarize
from .uncertainty import sample_realizations

__all__ = ["StudyResult", "run_study", "save_study"]


class StudyResult(NamedTuple):
    metrics: dict  # controller -> {metric: (B, ...) ndarray}
    summary: dict  # controller -> summarize(...)
    bands: dict  # controller -> {"t": (T,), "abs_error": (S, T, n), "u": (S, T, n)}
    wall_time: float  # s
    info: dict


def _take(tree, idx):
    return jax.tree.map(lambda v: v[idx], tree)


def run_study(scenario, controllers: dict, uncertainty, *, num: int = 1024, seed: int = 0,
              horizon: float = 4.0, config: MetricsConfig = MetricsConfig(),
              chunk: int = 256, band_subset: int = 128, band_every: int = 10,
              progress: Callable[[str], None] | None = print) -> StudyResult:
    """Run every controller (``{name: gains}``) over ``num`` realizations.

    Args:
        scenario: a :class:`~vntsmc_jax.scenarios.Scenario`.
        controllers: ``{name: gains pytree}``.
        uncertainty: an :class:`~vntsmc_jax.uncertainty.Uncertainty`.
        num, seed: batch size and PRNG seed (same seed, same realizations and results).
        horizon: seconds.
        config: metrics settings.
        chunk: realizations per compiled call (padded; progress is shown per chunk).
        band_subset, band_every: realizations and decimation of the recorded trajectories.
        progress: called with a line of text after each chunk (``None``: silent).
    """
    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    real = sample_realizations(uncertainty, jax.random.key(seed), num, scenario)
    chunk = max(1, min(chunk, num))
    noise = uncertainty.has_measurement_noise
    loops, bands_loops = {}, {}
    metrics_fn = jax.jit(batch_metrics, static_argnums=(0, 3))
    traj_fn = jax.jit(batch_trajectories, static_argnums=0)
    out_metrics, out_summary, out_bands = {}, {}, {}
    subset = _take(real, np.arange(min(band_subset, num)))
    for name, gains in controllers.items():
        kind = type(gains).__name__
        if kind not in loops:  # one loop per law: gains of the same kind never recompile
            loops[kind] = study_loop(scenario, gains, horizon=horizon, measurement_noise=noise)
            bands_loops[kind] = study_loop(scenario, gains, horizon=horizon,
                                           measurement_noise=noise, record_every=band_every)
        loop = loops[kind]
        loop.check_inputs(gains, scenario.x0)
        parts = []
        t0 = time.perf_counter()
        for start in range(0, num, chunk):
            idx = np.arange(start, start + chunk) % num  # the last chunk wraps (padding)
            batch, _ = shard_batch(_take(real, idx))
            m = metrics_fn(loop, gains, batch, config)
            m = unpad(jax.device_get(m), chunk)
            parts.append(jax.tree.map(lambda v, s=start: v[: min(chunk, num - s)], m))
            done = min(start + chunk, num)
            say(f"  {name}: {done}/{num} realizations, {time.perf_counter() - t0:.1f} s")
        m = jax.tree.map(lambda *v: np.concatenate(v, axis=0), *parts)
        out_metrics[name] = metrics_to_numpy(m)
        out_summary[name] = summarize(m)
        tr = traj_fn(bands_loops[kind], gains, subset)
        x1d = np.asarray(tr.x1d)
        out_bands[name] = {"t": np.asarray(tr.t[0]),
                           # recorded x1 is the measurement (the true state without noise)
                           "abs_error": np.abs(np.asarray(tr.x1) - x1d),
                           "u": np.asarray(tr.u),
                           "diverged": np.asarray(tr.diverged)}
        s = out_summary[name]
        say(f"{name}: done in {time.perf_counter() - t0:.1f} s, diverged "
            f"{s['diverged']}/{s['realizations']}")
    info = {"scenario": scenario.name, "realizations": num, "seed": seed, "horizon": horizon,
            "settle_time": config.settle_time, "tolerance": config.tolerance,
            "devices": len(jax.devices()), "uncertainty": repr(uncertainty)}
    return StudyResult(out_metrics, out_summary, out_bands, time.perf_counter() - t_start, info)


def save_study(result: StudyResult, out_dir) -> list[Path]:
    """Write ``metrics.npz``, ``summary.json`` and the figures; returns the paths."""
    from ._study_plots import plot_bands, plot_metric_boxes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {f"{c}/{k}": v for c, ms in result.metrics.items() for k, v in ms.items()}
    paths = [out / "metrics.npz", out / "summary.json"]
    np.savez(paths[0], **arrays)
    doc = {"info": result.info, "wall_time_s": result.wall_time, "controllers": result.summary}
    paths[1].write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    paths += plot_bands(result.bands, out, result.info)
    paths.append(plot_metric_boxes(result.metrics, out / "metrics_boxplots.png", result.info))
    return paths
