"""Reproduction of the paper's 2-DOF study (section 4) and a claim-by-claim report.

``docs/equations.md`` §7.

:func:`run_reproduction` simulates NTSMC1-3 and AVNTSMC with the paper's setup,
writes one ``.npz`` per controller (public format: float64 ``t (N,)``,
``q (N,2)``, ``qd (N,2)``, ``e (N,2)``, ``tau (N,2)`` at the control instants
``t_k = k Ts``; extra keys ``dq``, ``s``, ``b_hat``), paper-style figures, and
``report.md`` / ``report.json`` comparing every claim of the paper with what the
faithful laws do.  It never changes a law to match a figure: it reports, and it
shows which option of ``docs/equations.md`` (§4-§6) or which small change of ς recovers each claim.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from vntsmc_jax import (
    MetricsConfig,
    gains_to_dict,
    load_gains,
    paper,
    program_key,
    require_float64,
    trajectory_metrics,
)
from vntsmc_jax.io import dumps

from .specs import ReproduceSpec

__all__ = [
    "ACCEPTABLE_ERROR",
    "CLAIMS",
    "CHATTER_THRESHOLD",
    "Claim",
    "ReproduceSpec",
    "controller_metrics",
    "deterministic_window",
    "evaluate_claims",
    "reproduce_job",
    "run_reproduction",
]

D = ReproduceSpec()

#: "Acceptable level" of tracking error after 1.5 s (rad): the paper calls NTSMC1's
#: 0.07 rad not acceptable, so the threshold must lie below it.
ACCEPTABLE_ERROR = 0.05
#: Torque total variation per second (N·m/s) above which a torque "chatters".
#: Smooth runs here stay near 10^2, chattering ones reach 10^4.
CHATTER_THRESHOLD = 1000.0
#: Relative tolerance for "about" numbers in the paper's text.
ABOUT = 0.3
#: Error magnitude (rad) at which a run is said to have lost tracking.
LOST_TRACKING = 1.0
SETTLE = 1.5


def controller_metrics(t, e, tau, saturation=paper.SATURATION, diverged=False,
                       divergence_time=math.inf, u_raw=None) -> dict:
    """The report's metrics of one recorded run: :func:`~vntsmc_jax.trajectory_metrics`.

    The definitions are the engine's (the study's and the tuner's), with the settled window
    and the transient split at :data:`SETTLE` = 1.5 s and tracking lost at
    :data:`LOST_TRACKING` = 1 rad.

    Args:
        t: (N,) sample times; e: (N, n) tracking error; tau: (N, n) applied torque;
        u_raw: (N, n) law output before saturation (default: a run is saturated where
            the applied torque sits at the limit).

    Returns:
        dict of per-joint lists and scalars: ``rms_error_after_1_5s``,
        ``max_error_after_1_5s``, ``joint1_overshoot`` (largest excursion of e1 to the
        side opposite its initial sign in the first 1.5 s), ``peak_torque``,
        ``saturated_fraction`` (per joint), ``torque_tv_per_s`` (chattering index),
        ``lost_tracking_time`` (first t with max|e| > 1 rad, or None),
        ``diverged``, ``divergence_time``.
    """
    t, e, tau = (np.asarray(a, dtype=float) for a in (t, e, tau))
    dt = float(t[1] - t[0])
    if u_raw is None:
        lim = np.broadcast_to(np.asarray(saturation, float), tau.shape[1:])
        at_limit = np.abs(tau) >= lim * (1 - 1e-12)
        u_raw = np.where(at_limit, tau * 2.0, tau)
    horizon = len(t) * dt
    has_late = bool(np.any(t >= SETTLE - 1e-12))
    settle = SETTLE if has_late else (len(t) - 1) * dt  # a run shorter than 1.5 s
    m = trajectory_metrics(e, tau, np.asarray(u_raw, float), sampling_period=dt,
                           saturation=saturation,
                           config=MetricsConfig(settle_time=settle, lost_tracking=LOST_TRACKING),
                           diverged=diverged, divergence_time=divergence_time)
    lost = float(m.lost_tracking_time)
    nan = [math.nan] * e.shape[1]
    return {
        "rms_error_after_1_5s": np.asarray(m.rms_error_settled).tolist() if has_late else nan,
        "max_error_after_1_5s": np.asarray(m.max_error_settled).tolist() if has_late else nan,
        "joint1_overshoot": float(m.overshoot),
        "peak_torque": np.asarray(m.peak_torque).tolist(),
        "saturated_fraction": np.asarray(m.saturated_fraction).tolist(),
        "torque_tv_per_s": np.asarray(m.torque_variation).tolist(),
        "lost_tracking_time": lost if lost < horizon else None,
        "diverged": bool(diverged),
        "divergence_time": None if not math.isfinite(divergence_time) else float(divergence_time),
    }


class Claim(NamedTuple):
    """One statement of the paper's section 4, with how it is checked."""

    key: str
    text: str
    paper: str
    measure: Callable[[dict], Any]  # metrics by controller -> our value
    holds: Callable[[Any], bool]


def _about(x, target) -> bool:
    return abs(x - target) <= ABOUT * abs(target)


def _fmt(v) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


CLAIMS = (
    Claim(
        "acceptable_after_1_5s",
        f"NTSMC2, NTSMC3 and AVNTSMC errors reach an acceptable level (max |e| ≤ "
        f"{ACCEPTABLE_ERROR} rad on both joints after 1.5 s)",
        "yes, all three",
        lambda m: {k: max(m[k]["max_error_after_1_5s"]) for k in ("NTSMC2", "NTSMC3", "AVNTSMC")},
        lambda v: all(x <= ACCEPTABLE_ERROR for x in v.values()),
    ),
    Claim(
        "ntsmc1_joint2_error",
        "NTSMC1 joint-2 error still about 0.07 rad after 1.5 s (max |e2| after 1.5 s)",
        "0.07 rad",
        lambda m: m["NTSMC1"]["max_error_after_1_5s"][1],
        lambda v: _about(v, 0.07),
    ),
    Claim(
        "ntsmc2_overshoot",
        "NTSMC2 joint-1 overshoot in the first 1.5 s",
        "0.22 rad",
        lambda m: m["NTSMC2"]["joint1_overshoot"],
        lambda v: _about(v, 0.22),
    ),
    Claim(
        "ntsmc3_overshoot",
        "NTSMC3 joint-1 overshoot in the first 1.5 s",
        "0.26 rad",
        lambda m: m["NTSMC3"]["joint1_overshoot"],
        lambda v: _about(v, 0.26),
    ),
    Claim(
        "chattering",
        f"NTSMC2 and NTSMC3 torques chatter (torque TV > {CHATTER_THRESHOLD:g} N·m/s on a joint); "
        "NTSMC1 and AVNTSMC are smooth (TV below it on both joints)",
        "NTSMC2, NTSMC3 chatter; NTSMC1, AVNTSMC smooth",
        lambda m: {k: max(m[k]["torque_tv_per_s"])
                   for k in ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC")},
        lambda v: v["NTSMC2"] > CHATTER_THRESHOLD and v["NTSMC3"] > CHATTER_THRESHOLD
        and v["NTSMC1"] <= CHATTER_THRESHOLD and v["AVNTSMC"] <= CHATTER_THRESHOLD,
    ),
    Claim(
        "avntsmc_peak_torque",
        "AVNTSMC peak torques about 36 N·m (joint 1) and 12 N·m (joint 2)",
        "[36, 12] N·m",
        lambda m: m["AVNTSMC"]["peak_torque"],
        lambda v: _about(v[0], 36.0) and _about(v[1], 12.0),
    ),
)


#: The paper's described behaviour, split per controller: (label, test on its metrics).
BEHAVIOUR = {
    "NTSMC1": (
        ("joint-2 error ≈ 0.07 rad after 1.5 s",
         lambda m: _about(m["max_error_after_1_5s"][1], 0.07)),
        ("smooth torque", lambda m: max(m["torque_tv_per_s"]) <= CHATTER_THRESHOLD),
    ),
    "NTSMC2": (
        ("acceptable after 1.5 s", lambda m: max(m["max_error_after_1_5s"]) <= ACCEPTABLE_ERROR),
        ("overshoot ≈ 0.22 rad", lambda m: _about(m["joint1_overshoot"], 0.22)),
        ("chattering torque", lambda m: max(m["torque_tv_per_s"]) > CHATTER_THRESHOLD),
    ),
    "NTSMC3": (
        ("acceptable after 1.5 s", lambda m: max(m["max_error_after_1_5s"]) <= ACCEPTABLE_ERROR),
        ("overshoot ≈ 0.26 rad", lambda m: _about(m["joint1_overshoot"], 0.26)),
        ("chattering torque", lambda m: max(m["torque_tv_per_s"]) > CHATTER_THRESHOLD),
    ),
    "AVNTSMC": (
        ("acceptable after 1.5 s", lambda m: max(m["max_error_after_1_5s"]) <= ACCEPTABLE_ERROR),
        ("smooth torque", lambda m: max(m["torque_tv_per_s"]) <= CHATTER_THRESHOLD),
        ("peak torque ≈ [36, 12] N·m", lambda m: _about(m["peak_torque"][0], 36.0)
         and _about(m["peak_torque"][1], 12.0)),
    ),
}


def behaviour(name: str, m: dict) -> dict:
    """Which parts of the paper's description of controller ``name`` hold for metrics ``m``."""
    return {label: bool(test(m)) for label, test in BEHAVIOUR.get(name, ())}


def evaluate_claims(metrics: dict) -> list[dict]:
    """Each claim of :data:`CLAIMS` with the paper's value, ours, and whether it holds."""
    rows = []
    for c in CLAIMS:
        ours = c.measure(metrics)
        rows.append({"key": c.key, "claim": c.text, "paper": c.paper, "ours": ours,
                     "holds": bool(c.holds(ours))})
    return rows


def _run(loop, gains):
    tr = loop(gains, paper.TRUE_PARAMS, paper.MODEL_PARAMS, paper.X0)
    return {k: np.asarray(v) for k, v in tr._asdict().items()}


def deterministic_window(loop, gains, perturbation=1e-13, threshold=1e-9, base=None) -> float:
    """Time until a ``perturbation`` of the initial joint angles moves ``q`` by ``threshold``.

    Past this time the loop is chaotic at round-off level, so two correct
    implementations can only be compared statistically.  ``base`` is the
    unperturbed run of ``loop`` with ``gains`` if it is already at hand.
    """
    base = _run(loop, gains) if base is None else base
    x0 = paper.X0
    pert = loop(gains, paper.TRUE_PARAMS, paper.MODEL_PARAMS,
                (x0.x1 + perturbation, x0.x2))
    d = np.max(np.abs(np.asarray(pert.x1) - base["x1"]), axis=1)
    over = np.nonzero(d > threshold)[0]
    return float(base["t"][over[0]]) if over.size else float(base["t"][-1])


#: Variants shown in the report: the options of ``docs/equations.md`` and small changes of
#: ς ("default reading": every option at its default, the faithful laws).
VARIANTS = (
    ("faithful (default reading)", {}, None),
    ("norm = Frobenius", {"norm": "fro"}, None),
    ("Coriolis on q̇_d (paper's literal (50)-(51))", {"coriolis_velocity": "desired"}, None),
    ("Christoffel C (plant and model)", {"coriolis": "christoffel"}, None),
    ("Ts = 0.05 ms (10× faster sampling)", {"sampling_period": 5e-5}, None),
    ("ς = 0.003", {}, 0.003),
    ("ς = 0.01", {}, 0.01),
    ("ς = 0.03", {}, 0.03),
    ("ς = 0.05", {}, 0.05),
    ("ς = 0.1", {}, 0.1),
    ("AVNTSMC rates d ÷ 10", {"d_scale": 0.1}, None),
    ("AVNTSMC rates d ÷ 10, ς = 0.05", {"d_scale": 0.1}, 0.05),
    ("AVNTSMC rates d ÷ 100, ς = 0.05", {"d_scale": 0.01}, 0.05),
)


def _loops(gains_by_name: dict, options: dict, horizon: float, cache=None) -> dict:
    """One ClosedLoop per :func:`~vntsmc_jax.program_key` of the gains, for these options
    (reused across the gains of one key, and across calls sharing ``cache``: a new loop
    compiles anew)."""
    cache = {} if cache is None else cache
    opts = dict(options)
    frozen = tuple(sorted(opts.items()))
    coriolis = opts.pop("coriolis", "paper")
    ctrl_opts = {k: opts.pop(k) for k in ("norm", "coriolis_velocity") if k in opts}
    loops = {}
    for g in gains_by_name.values():
        key = (frozen, horizon, program_key(g))
        if key not in cache:
            cache[key] = paper.closed_loop(g, horizon=horizon, coriolis=coriolis, **ctrl_opts,
                                           **opts)
        loops[program_key(g)] = cache[key]
    return loops


def _simulate_all(gains_by_name: dict, options: dict, horizon: float, varsigma=None,
                  cache=None):
    options = dict(options)
    d_scale = options.pop("d_scale", None)
    loops = _loops(gains_by_name, options, horizon, cache)
    runs = {}
    for name, g in gains_by_name.items():
        if varsigma is not None:
            g = g._replace(varsigma=jnp.full_like(g.varsigma, varsigma))
        if d_scale is not None and program_key(g) == ("avntsmc", None):  # constant AVNTSMC
            g = g._replace(d1=g.d1 * d_scale, d2=g.d2 * d_scale, d3=g.d3 * d_scale)
        runs[name] = _run(loops[program_key(g)], g)
    return runs, loops


def initial_model_torque() -> list[float]:
    """Torque the laws ask for at ``t = 0`` with the robust term removed (b = 0).

    This is the model-based part ``-M0 (Υ⁻¹Λ⁻¹ sig(ε', 2-r) - q̈d) + C0 q̇ + g0`` at the
    paper's initial state; with k4_0 = 97 it bounds the peak torque from below.
    """
    g = paper.GAINS["NTSMC1"]._replace(b1=jnp.asarray(0.0), b2=jnp.asarray(0.0),
                                       b3=jnp.asarray(0.0))
    ctrl = paper.controller_for(g)
    u, _, _ = ctrl.step(g, ctrl.init(g), paper.X0, paper.reference(jnp.asarray(0.0)),
                        paper.MODEL_PARAMS, paper.SAMPLING_PERIOD)
    return np.asarray(u).tolist()


def _metrics_of(run) -> dict:
    return controller_metrics(run["t"], run["e"], run["u"], diverged=run["diverged"],
                              divergence_time=float(run["divergence_time"]), u_raw=run["u_raw"])


def run_reproduction(out=D.out, horizon: float = D.horizon, extra_gains=None,
                     variants: bool = D.variants, figures: bool = True, log=print) -> dict:
    """Simulate the paper's study and write npz files, figures and the report.

    Args:
        out: output directory.
        horizon: simulated seconds (the paper shows 6 s).
        extra_gains: optional ``{name: gains}`` simulated alongside the paper's four
            (e.g. tuned gains from ``vntsmc tune``): constant gains of either law, or
            :class:`~vntsmc_jax.ScheduledGains` (each schedule on its own loop).
        variants: also run the options (``docs/equations.md`` §4-§6) and ς changes of
            :data:`VARIANTS`.
        figures: write PNG figures.
        log: progress printer.

    Returns:
        The report as a dict (also written to ``out/report.json``).
    """
    require_float64("the reproduction")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    gains = dict(paper.GAINS)
    gains.update(extra_gains or {})
    cache = {}  # the ς and adaptation-rate variants run on the faithful loops
    runs, loops = _simulate_all(gains, {}, horizon, cache=cache)
    for name, r in runs.items():
        np.savez(out / f"{name}.npz", t=r["t"], q=r["x1"], qd=r["x1d"], e=r["e"], tau=r["u"],
                 dq=r["x2"], s=r["s"], b_hat=r["b_hat"])
        log(f"  {name}: simulated {horizon:g} s, wrote {name}.npz")
    metrics = {name: _metrics_of(r) for name, r in runs.items()}
    claims = evaluate_claims(metrics)
    windows = {}
    for name in paper.CONTROLLERS:
        g = paper.GAINS[name]
        windows[name] = deterministic_window(loops[program_key(g)], g, base=runs[name])
    log("  deterministic windows (s): " + ", ".join(f"{k} {v:.3f}" for k, v in windows.items()))
    variant_rows = []
    if variants:
        for label, options, vs in VARIANTS[1:]:
            vruns, _ = _simulate_all(dict(paper.GAINS), options, horizon, vs, cache=cache)
            vmetrics = {k: _metrics_of(r) for k, r in vruns.items()}
            vclaims = evaluate_claims(vmetrics)
            variant_rows.append({"variant": label, "options": options, "varsigma": vs,
                                 "claims": {c["key"]: c["holds"] for c in vclaims},
                                 "behaviour": {k: behaviour(k, m) for k, m in vmetrics.items()},
                                 "ours": {c["key"]: c["ours"] for c in vclaims},
                                 "metrics": vmetrics})
            log(f"  variant {label}: {sum(c['holds'] for c in vclaims)}/{len(vclaims)} claims hold")
    wall = time.perf_counter() - t_start
    report = {
        "horizon_s": horizon,
        "sampling_period_s": paper.SAMPLING_PERIOD,
        "integrator": "rk4, 1 step per sample",
        "settings": {"acceptable_error_rad": ACCEPTABLE_ERROR,
                     "chatter_threshold_Nm_per_s": CHATTER_THRESHOLD, "about_rel_tol": ABOUT},
        "claims": claims,
        "behaviour": {k: behaviour(k, m) for k, m in metrics.items()},
        "metrics": metrics,
        "deterministic_window_s": windows,
        "initial_model_torque_Nm": initial_model_torque(),
        "variants": variant_rows,
        "gains": {k: gains_to_dict(g) for k, g in gains.items()},
        "wall_time_s": wall,
    }
    (out / "report.json").write_text(dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(_markdown(report))
    if figures:
        from . import reproduce_plots

        for i, (name, r) in enumerate(runs.items(), start=1):
            reproduce_plots.plot_run(r, f"Figure {i}: {name}", out / f"fig{i}_{name}.png")
        reproduce_plots.plot_overview(runs, out / "overview.png")
        if variants:
            reproduce_plots.plot_varsigma_sweep(report, out / "varsigma_sweep.png")
    log(f"  wrote report.md, report.json and figures to {out} ({wall:.1f} s)")
    return report


def _markdown(rep: dict) -> str:
    L = []
    L.append("# Reproduction of the paper's 2-DOF study\n")
    L.append(
        f"Faithful laws (default reading of docs/equations.md), {rep['horizon_s']:g} s, Ts = "
        f"{rep['sampling_period_s'] * 1e3:g} ms, zero-order hold, ±80 N·m saturation, "
        f"{rep['integrator']}. Wall time {rep['wall_time_s']:.1f} s.\n"
    )
    L.append("## Claims\n")
    L.append("| claim | paper | ours | holds |")
    L.append("|---|---|---|---|")
    for c in rep["claims"]:
        cell = c["claim"].replace("|", "\\|")
        L.append(f"| {cell} | {c['paper']} | {_fmt(c['ours'])} | "
                 f"{'yes' if c['holds'] else '**no**'} |")
    n_hold = sum(c["holds"] for c in rep["claims"])
    L.append(f"\n{n_hold} of {len(rep['claims'])} claims hold for the faithful laws.\n")
    if rep["horizon_s"] < SETTLE:
        L.append(f"The runs last {rep['horizon_s']:g} s, less than the {SETTLE:g} s the claims "
                 f"refer to: the errors after {SETTLE:g} s are undefined (nan), so the claims "
                 "about them cannot hold here, and the overshoots cover only the simulated "
                 "time.\n")
    L.append("## Metrics per controller\n")
    L.append("| controller | RMS e after 1.5 s (rad) | max e after 1.5 s (rad) | joint-1 overshoot "
             "(rad) | peak τ (N·m) | saturated fraction | torque TV (N·m/s) | lost tracking at (s) "
             "| diverged at (s) |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for name, m in rep["metrics"].items():
        L.append(
            f"| {name} | {_fmt(m['rms_error_after_1_5s'])} | {_fmt(m['max_error_after_1_5s'])} | "
            f"{m['joint1_overshoot']:.3f} | {_fmt(m['peak_torque'])} | "
            f"{_fmt(m['saturated_fraction'])} | {_fmt(m['torque_tv_per_s'])} | "
            f"{_fmt(m['lost_tracking_time']) if m['lost_tracking_time'] is not None else '-'} | "
            f"{_fmt(m['divergence_time']) if m['divergence_time'] is not None else '-'} |"
        )
    tau0 = rep["initial_model_torque_Nm"]
    L.append(f"\nAt t = 0 the model-based part of either law alone (robust term removed) asks for "
             f"τ = [{tau0[0]:.1f}, {tau0[1]:.1f}] N·m at the paper's initial state (mostly the "
             f"model gravity with k4_0 = 97). With the paper's λ and p/q, s < 0 on both joints "
             f"at t = 0, so the robust term only adds to it: a joint-1 peak of 36 N·m is out of "
             f"reach of laws (12) and (30) from the paper's initial state.\n")
    L.append("\n## Deterministic windows\n")
    L.append("Time until a 1e-13 rad change of the initial angles moves q by more than 1e-9 rad. "
             "Past it the sampled loops are chaotic at round-off level: two correct "
             "implementations agree there only statistically.\n")
    L.append("| controller | window (s) |")
    L.append("|---|---|")
    for k, v in rep["deterministic_window_s"].items():
        L.append(f"| {k} | {v:.4f} |")
    if rep["variants"]:
        L.append("\n## What recovers the claims\n")
        L.append("Each row re-runs all four controllers with one option of docs/equations.md "
                 "or one change of ς (both joints, all controllers). The laws are never "
                 "altered.\n")
        keys = [c["key"] for c in rep["claims"]]
        L.append("| variant | " + " | ".join(keys) + " | holds |")
        L.append("|---|" + "---|" * (len(keys) + 1))
        faithful = {c["key"]: c["holds"] for c in rep["claims"]}
        rows = [("faithful (default reading)", faithful)] + [
            (v["variant"], v["claims"]) for v in rep["variants"]]
        for label, cl in rows:
            L.append(f"| {label} | " + " | ".join("yes" if cl[k] else "no" for k in keys)
                     + f" | {sum(cl.values())}/{len(keys)} |")
        L.append("\n### Per controller\n")
        L.append("How much of the paper's description of each controller holds under each "
                 "variant (conditions as in the claims above).\n")
        names = list(BEHAVIOUR)
        L.append("| variant | " + " | ".join(names) + " |")
        L.append("|---|" + "---|" * len(names))
        brows = [("faithful (default reading)", rep["behaviour"])] + [
            (v["variant"], v["behaviour"]) for v in rep["variants"]]
        for label, b in brows:
            cells = []
            for k in names:
                ok = [lab for lab, h in b[k].items() if h]
                cells.append(f"{len(ok)}/{len(b[k])}" + (" ✔" if len(ok) == len(b[k]) else ""))
            L.append(f"| {label} | " + " | ".join(cells) + " |")
        L.append("")
        for k in names:
            full = [label for label, b in brows if all(b[k].values())]
            L.append(f"- **{k}** ({'; '.join(lab for lab, _ in BEHAVIOUR[k])}): "
                     + (("fully recovered by: " + "; ".join(full)) if full
                        else "not fully recovered by any variant tried"))
        L.append("\nTracking after 1.5 s (max |e| per joint, rad) and chattering index "
                 "(max torque TV over joints, N·m/s) under each variant:\n")
        L.append("| variant | " + " | ".join(f"{k} max e" for k in rep["metrics"] if k in
                                             paper.GAINS) + " | " +
                 " | ".join(f"{k} TV" for k in rep["metrics"] if k in paper.GAINS) + " |")
        L.append("|---|" + "---|" * (2 * len(paper.GAINS)))
        for v in rep["variants"]:
            m = v["metrics"]
            L.append(f"| {v['variant']} | "
                     + " | ".join(_fmt(m[k]["max_error_after_1_5s"]) for k in paper.GAINS) + " | "
                     + " | ".join(_fmt(max(m[k]["torque_tv_per_s"])) for k in paper.GAINS) + " |")
    L.append("\n## How the claims are measured\n")
    L.append(f"- *acceptable level*: max |e_i| over [1.5 s, end] ≤ {ACCEPTABLE_ERROR} rad.")
    L.append("- *overshoot*: the largest excursion of e1 to the side opposite its initial sign "
             "within the first 1.5 s.")
    L.append(f"- *chatters* / *smooth*: total variation of the applied torque per second above / "
             f"below {CHATTER_THRESHOLD:g} N·m/s.")
    L.append(f"- *about x*: within ±{int(ABOUT * 100)} % of x.")
    L.append(f"- *lost tracking*: first sample with max |e_i| > {LOST_TRACKING} rad.")
    return "\n".join(L) + "\n"



def reproduce_job(spec: ReproduceSpec | None = None, /, **fields) -> dict:
    """Run the whole job: :func:`run_reproduction` of ``spec`` (default
    ``ReproduceSpec()``, with ``fields`` replaced), the gains files of ``spec.gains`` among
    the controllers (named by their upper-case file stems), then the claims' table.

    Returns:
        The report (:func:`run_reproduction`).
    """
    spec = replace(spec or D, **fields)
    spec.check(paper.SAMPLING_PERIOD)
    extra = {}
    for path in spec.gains:
        name = Path(path).stem.upper()
        extra[name if name not in extra else f"{name}{len(extra)}"] = load_gains(path, n=2)
    t0 = time.perf_counter()
    print(f"vntsmc reproduce: {spec.horizon:g} s, output in {spec.out}")
    rep = run_reproduction(spec.out, spec.horizon, extra_gains=extra, variants=spec.variants)
    print()
    print("claim".ljust(60), "holds")
    for c in rep["claims"]:
        print(c["key"].ljust(60), "yes" if c["holds"] else "NO")
    print(f"done in {time.perf_counter() - t0:.1f} s; see {Path(spec.out) / 'report.md'}")
    return rep
