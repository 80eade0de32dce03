"""The end-to-end tuning job behind ``vntsmc tune``: tune, baseline, validate, report.

Config file (JSON or TOML) keys, all optional: ``train_horizon``, ``validate_horizon``,
``weights`` (fields of :class:`~tuning.objective.Weights`), ``gradient`` (fields of
:class:`~tuning.problem.GradientOptions`), ``optimizer`` (fields of
:class:`~tuning.optimize.TuneConfig`), ``uncertainty`` (the study's uncertainty model:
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
import resource
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from vntsmc_jax import (
    default_uncertainty,
    get_scenario,
    load_gains,
    load_uncertainty,
    sample_realizations,
    save_gains,
    study_loop,
)
from vntsmc_jax.uncertainty import nominal_realizations, uncertainty_from_dict

from .baseline import continuation, random_search
from .objective import Weights
from .optimize import TuneConfig, tune
from .parameterization import parameterize, to_gains, to_raw
from .problem import GradientOptions, TuningProblem, take
from .report import metric_row, trajectories, write_figures, write_report

__all__ = ["DEFAULT_BUDGET", "load_config", "run_tuning", "uncertainty_of"]

#: Default tuning budget [s]: 100 s gradient stage + 100 s baseline, so that the whole
#: default job (with validation and figures) stays well under 5 minutes on 2 CPU cores.
DEFAULT_BUDGET = 200.0

_TOP = {"train_horizon", "validate_horizon", "weights", "gradient", "optimizer", "uncertainty",
        "free", "continuation"}
_SECTIONS = {"weights": Weights, "gradient": GradientOptions, "optimizer": TuneConfig}


def load_config(path) -> dict:
    """Read and validate a tuning config file (``.json`` or ``.toml``)."""
    if path is None:
        return {}
    text = Path(path).read_text()
    if str(path).endswith(".toml"):
        import tomllib

        cfg = tomllib.loads(text)
    else:
        try:
            cfg = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: the config must be an object")
    if "uncertainty" in cfg:
        u = cfg["uncertainty"]
        if isinstance(u, str):
            cfg["uncertainty"] = str((Path(path).parent / u).resolve())
        elif not isinstance(u, dict):
            raise ValueError(f"{path}: 'uncertainty' must be a file name or a table/object")
    bad = set(cfg) - _TOP
    if bad:
        raise ValueError(f"{path}: unknown config keys {sorted(bad)}; allowed {sorted(_TOP)}")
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


def uncertainty_of(cfg: dict, scenario):
    """The config's uncertainty model (file, inline table or the scenario default)."""
    u = cfg.get("uncertainty")
    if u is None:
        return default_uncertainty(scenario)
    if isinstance(u, str):
        return load_uncertainty(u, scenario)
    return uncertainty_from_dict(u, scenario)


def run_tuning(*, config=None, controller="avntsmc", init="paper", train=16, validate=64,
               steps=40, budget_seconds=DEFAULT_BUDGET, seed=0, out="results/tune", resume=False,
               plant="arm", progress=True) -> dict:
    """Run the whole job and write ``tuned_gains.json``, ``history.json``, ``report.md``, figures.

    ``budget_seconds`` is the tuning budget: half goes to the gradient stage (ς widening,
    then Adam, compilation included; it stops early after ``steps`` iterations or on
    patience), and the random-search baseline then gets exactly the wall time the
    gradient stage used.  Validation of the table and the figures come on top (about
    30-60 s here).  ``None``: no budget.

    Returns a summary dict (also written to ``summary.json``).
    """
    t_start = time.time()
    cpu_start = time.process_time()
    cfg = load_config(config)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sc = get_scenario(plant)
    if controller not in ("avntsmc", "ntsmc"):
        raise ValueError(f"--controller must be avntsmc or ntsmc, got {controller!r}")
    if init == "paper":
        name = "AVNTSMC" if controller == "avntsmc" else "NTSMC2"
        if name not in sc.gains:
            raise ValueError(f"scenario {plant!r} has no {name} gains; pass --init FILE")
        g0 = sc.gains[name]
    else:
        g0 = load_gains(init, n=sc.plant.n)
        if (controller == "ntsmc") != (type(g0).__name__ == "NTSMCGains"):
            raise ValueError(f"{init}: gains are not {controller} gains")
    if train < 1 or validate < 1 or steps < 0:
        raise ValueError("--train and --validate must be >= 1 and --steps >= 0")
    weights = _section(cfg, "weights")
    gopts = _section(cfg, "gradient")
    ocfg = _section(cfg, "optimizer", steps=steps)
    unc = uncertainty_of(cfg, sc)
    par = parameterize(g0, free=cfg.get("free"))
    key = jax.random.key(seed)
    va = sample_realizations(unc, key, validate, sc)  # = vntsmc study --seed SEED
    tr = sample_realizations(unc, jax.random.fold_in(key, 1), train, sc)
    pb = TuningProblem(sc, par, tr, va, weights=weights, gradient=gopts,
                       measurement_noise=unc.has_measurement_noise,
                       train_horizon=float(cfg.get("train_horizon", 2.0)),
                       validate_horizon=float(cfg.get("validate_horizon", 4.0)))
    raw0 = to_raw(par)
    # Stage 1 (forward only): leave the chattering regime where gradients overflow.
    t0 = time.time()
    scores = []
    if cfg.get("continuation", True) and not resume:
        if progress:
            print("boundary-layer continuation (gradients overflow in the chattering regime):")
        raw0, scores = continuation(pb, raw0, progress=progress)
    budget = math.inf if budget_seconds is None else float(budget_seconds) / 2
    if not budget > 0:
        raise ValueError(f"--budget-seconds must be > 0, got {budget_seconds}")
    ocfg = ocfg._replace(budget_seconds=min(ocfg.budget_seconds, budget - (time.time() - t0)))
    if progress:
        print(f"Adam on {train} training realizations, validating on {validate}:")
    res = tune(pb, raw0, ocfg, out=out, resume=resume, progress=progress)
    grad_wall = time.time() - t0
    save_gains(res.gains, out / "tuned_gains.json")
    if res.interrupted:
        print(f"interrupted: best gains so far written to {out / 'tuned_gains.json'}")
        return {"interrupted": True}
    # Baseline at equal wall time, from the same start.
    if progress:
        print(f"random-search baseline, {grad_wall:.0f} s budget:")
    base = random_search(pb, to_raw(par), grad_wall, seed=seed + 1, progress=progress)
    save_gains(to_gains(par, base["raw"]), out / "baseline_gains.json")
    # Validation table.
    if progress:
        print(f"validation table on {validate} realizations ...", flush=True)
    rows = []
    for name in ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC"):
        if name in sc.gains:
            v, _, m = pb.objective(sc.gains[name])
            rows.append(metric_row(f"{name} (paper)", v, m))
    v, _, m = pb.objective(res.gains)
    rows.append(metric_row(f"tuned {controller}", v, m))
    vb, _, mb = pb.objective(to_gains(par, base["raw"]))
    rows.append(metric_row("random search", vb, mb))
    # Figures.
    if progress:
        print("figures ...", flush=True)
    vh = pb.eval_loop.num_steps * sc.sampling_period
    nloop = study_loop(sc, g0, horizon=vh)
    nom = take(nominal_realizations(sc, 1), 0)
    before = nloop(g0, nom.true_params, nom.model_params, nom.x0, nom.disturbance_params)
    after = nloop(res.gains, nom.true_params, nom.model_params, nom.x0, nom.disturbance_params)
    bloop = study_loop(sc, g0, horizon=vh, measurement_noise=unc.has_measurement_noise,
                       record_every=20)
    sub = take(va, jnp.arange(min(validate, 32)))
    bands = {}
    for lab, g in (("paper gains", g0), ("tuned", res.gains)):
        trj = trajectories(bloop, g, sub)
        bands[lab] = (jax.device_get(trj.t[0]), jax.device_get(trj.e))
    hist = dict(res.history)
    hist["continuation"] = [{"varsigma_factor": f, "train_objective": s} for f, s in scores]
    hist["baseline"] = base["history"]
    (out / "history.json").write_text(json.dumps(hist, indent=1))
    write_figures(out, hist, nominal_before=before, nominal_after=after, bands=bands)
    wall = time.time() - t_start
    cpu = time.process_time() - cpu_start
    vl = res.history.get("val_loss") or [math.nan]
    comparison = {"gradient_wall": grad_wall, "gradient_validation": res.best_validation,
                  "widened_validation": vl[0],
                  "baseline_wall": base["wall"], "baseline_validation": base["validation"],
                  "baseline_evaluations": base["evaluations"]}
    conf = {"plant": plant, "train": train, "validate": validate, "seed": seed,
            "train_horizon": pb.train_loop.num_steps * sc.sampling_period,
            "validate_horizon": pb.eval_loop.num_steps * sc.sampling_period}
    write_report(out / "report.md", initial=g0, tuned=res.gains, rows=rows,
                 comparison=comparison, config=conf, wall=wall)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    summary = {"rows": rows, "comparison": comparison, "wall_seconds": wall, "cpu_seconds": cpu,
               "peak_rss_mb": peak, "skipped": res.skipped, "compiles": res.compiles}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if progress:
        print(f"wrote {out}/tuned_gains.json, history.json, report.md, figures")
        print(f"total wall time {wall:.0f} s (CPU {cpu:.0f} s), peak RSS {peak:.0f} MB")
    return summary
