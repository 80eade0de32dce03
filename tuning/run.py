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
from .parameterization import (
    parameterize,
    raw_from_json,
    raw_to_json,
    to_gains,
    to_raw,
)
from .problem import GradientOptions, TuningProblem, take
from .report import comparison_lines, metric_row, trajectories, write_figures, write_report

__all__ = ["DEFAULT_BUDGET", "default_horizons", "load_config", "run_tuning", "uncertainty_of"]

#: Default tuning budget [s]: a third for the gradient stage (widening + gradient descent), then the
#: fair baseline (the gradient's time) and the paper-start baseline (the whole stage's time), so
#: that the whole default job (with validation and figures) stays under 5 minutes on 2
#: CPU cores.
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
    th, vh, st = scenario.tuning_defaults()
    st = cfg.get("weights", {}).get("settle_time", st)
    return (float(cfg.get("train_horizon", th)), float(cfg.get("validate_horizon", vh)),
            float(st))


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

    ``budget_seconds`` is the tuning budget.  A third goes to the gradient stage (ς
    widening, then gradient descent with a line search, compilation included; it stops
    early after ``steps`` iterations, on patience, or when the line search finds no
    descent).  Two random-search baselines follow, over the same parameterization
    and training objective:

    * the *fair* baseline starts where the gradient starts (the widened gains) and gets its
      wall time: it tests whether the gradients pay off;
    * the *paper-start* baseline starts from the initial gains and gets the whole
      gradient stage's wall time (widening + gradient): it tests the whole pipeline.

    Validation of the table and the figures come on top (about 30-60 s here).
    ``None``: no budget.

    Horizons (config ``train_horizon``, ``validate_horizon``) and the objective's settle
    time (``weights.settle_time``) default to 2 s / 4 s / 0.5 s on the arm, and to half
    the scenario's horizon for both / a tenth of it for other plants.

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
        g0 = sc.gains[sc.preset(controller)]
    else:
        g0 = load_gains(init, n=sc.plant.n)
        if (controller == "ntsmc") != (type(g0).__name__ == "NTSMCGains"):
            raise ValueError(f"{init}: gains are not {controller} gains")
    if train < 1 or validate < 1 or steps < 0:
        raise ValueError("--train and --validate must be >= 1 and --steps >= 0")
    th, vh, settle = default_horizons(sc, cfg)
    weights = _section(cfg, "weights", settle_time=settle)
    gopts = _section(cfg, "gradient")
    ocfg = _section(cfg, "optimizer", steps=steps)
    unc = uncertainty_of(cfg, sc)
    par = parameterize(g0, free=cfg.get("free"))
    key = jax.random.key(seed)
    va = sample_realizations(unc, key, validate, sc)  # = vntsmc study --seed SEED
    tr = sample_realizations(unc, jax.random.fold_in(key, 1), train, sc)
    pb = TuningProblem(sc, par, tr, va, weights=weights, gradient=gopts,
                       measurement_noise=unc.has_measurement_noise,
                       train_horizon=th, validate_horizon=vh)
    raw0 = to_raw(par)
    # Stage 1 (forward only): leave the chattering regime where gradients overflow.
    t0 = time.time()
    scores = []
    wide_file = out / "widened_raw.json"
    if cfg.get("continuation", True) and not resume:
        if progress:
            print("boundary-layer continuation (gradients overflow in the chattering regime):")
        raw0, scores = continuation(pb, raw0, progress=progress)
        wide_file.write_text(json.dumps(raw_to_json(raw0)))
    elif resume and wide_file.exists():
        raw0 = raw_from_json(par, json.loads(wide_file.read_text()))
    raw_wide = dict(raw0)
    cont_wall = time.time() - t0
    budget = math.inf if budget_seconds is None else float(budget_seconds) / 3
    if not budget > 0:
        raise ValueError(f"--budget-seconds must be > 0, got {budget_seconds}")
    ocfg = ocfg._replace(budget_seconds=min(ocfg.budget_seconds, budget - cont_wall))
    if progress:
        print(f"gradient descent (Adam direction, line search) on {train} training "
              f"realizations, validating on {validate}:")
    res = tune(pb, raw0, ocfg, out=out, resume=resume, progress=progress)
    grad_wall = time.time() - t0
    adam_wall = grad_wall - cont_wall
    save_gains(res.gains, out / "tuned_gains.json")
    if res.interrupted:
        print(f"interrupted: best gains so far written to {out / 'tuned_gains.json'}")
        return {"interrupted": True}
    # Fair baseline: the same start as the gradient (the widened gains), its wall time; as
    # many candidates per batched call as the line search tries.
    pop = ocfg.line_search or TuneConfig._field_defaults["line_search"]
    if progress:
        print(f"fair baseline: random search from the widened gains, {adam_wall:.0f} s "
              "(the gradient's time):")
    fair = random_search(pb, raw_wide, adam_wall, population=pop, seed=seed + 2,
                         progress=progress)
    save_gains(to_gains(par, fair["raw"]), out / "fair_baseline_gains.json")
    # Paper-start baseline: the initial gains, the whole gradient stage's time.
    if progress:
        print(f"paper-start baseline: random search from the initial gains, {grad_wall:.0f} s "
              "(widening + gradient):")
    base = random_search(pb, to_raw(par), grad_wall, population=pop, seed=seed + 1,
                         progress=progress)
    save_gains(to_gains(par, base["raw"]), out / "baseline_gains.json")
    # Validation table.
    if progress:
        print(f"validation table on {validate} realizations ...", flush=True)
    rows = []
    for name in ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC"):
        if name in sc.gains:
            v, _, m = pb.objective(sc.gains[name])
            rows.append(metric_row(f"{name} (paper)", v, m))
    v, _, m = pb.objective(to_gains(par, raw_wide))
    rows.append(metric_row("widened ς only (stage 1, no gradient)", v, m))
    v, _, m = pb.objective(res.gains)
    rows.append(metric_row(f"tuned {controller} (widening + gradient)", v, m))
    rows.append(metric_row("fair baseline: widening + random search", fair["validation"],
                           fair["validation_metrics"]))
    rows.append(metric_row("paper-start baseline: random search only", base["validation"],
                           base["validation_metrics"]))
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
    hist["fair_baseline"] = fair["history"]
    hist["widening_wall"] = cont_wall
    (out / "history.json").write_text(json.dumps(hist, indent=1))
    write_figures(out, hist, nominal_before=before, nominal_after=after, bands=bands,
                  scenario=sc)
    wall = time.time() - t_start
    cpu = time.process_time() - cpu_start
    vl = res.history.get("val_loss") or [math.nan]
    comparison = {"gradient_wall": grad_wall, "gradient_validation": res.best_validation,
                  "widening_wall": cont_wall, "adam_wall": adam_wall,
                  "adam_iterations": len(res.history["iteration"]),
                  "widened_validation": vl[0],
                  "fair_baseline_wall": fair["wall"],
                  "fair_baseline_validation": fair["validation"],
                  "fair_baseline_evaluations": fair["evaluations"],
                  "adam_beats_fair_baseline": bool(res.best_validation < fair["validation"]),
                  "baseline_wall": base["wall"], "baseline_validation": base["validation"],
                  "baseline_evaluations": base["evaluations"],
                  "gradient_stop": res.history.get("stop", "")}
    best = min((res.best_validation, "the gradient tuner", "tuned_gains.json"),
               (fair["validation"], "the fair baseline", "fair_baseline_gains.json"),
               (base["validation"], "the paper-start baseline", "baseline_gains.json"),
               key=lambda t: t[0] if math.isfinite(t[0]) else math.inf)
    comparison.update(best_method=best[1], best_gains_file=best[2])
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
        print(f"validation objective on {validate} realizations "
              "(lower is better; diverged runs counted):")
        for r in rows:
            print(f"  {r['name']:<45s} {r['objective']:9.4g}  diverged {r['diverged']}")
        print("\n".join(comparison_lines(comparison)))
        print(f"wrote {out}/tuned_gains.json, history.json, report.md, figures")
        print(f"total wall time {wall:.0f} s (CPU {cpu:.0f} s), peak RSS {peak:.0f} MB")
    return summary
