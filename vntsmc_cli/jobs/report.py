"""Report and figures of a tuning job (markdown + matplotlib): ``report.md``, ``progress.png``,
``nominal_before_after.png``, ``test_bands.png``.

The backend is left to matplotlib (``vntsmc``'s ``main`` sets ``MPLBACKEND=Agg``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .scenario_defaults import error_limit

__all__ = ["initial_label", "plot_progress", "write_figures", "write_report"]

#: The scenario whose presets are the paper's gains (53)-(56).
PAPER_SCENARIO = "arm"


def initial_label(plant: str, init: str) -> str:
    """What the initial gains of a tuning run are called in its figures: ``"paper gains"``
    for the paper's arm started from its preset, ``"preset gains"`` for another scenario's
    preset, ``"initial gains"`` for a gains file (``--init FILE``).

    >>> initial_label("arm", "paper"), initial_label("spacecraft", "paper")
    ('paper gains', 'preset gains')
    >>> initial_label("arm", "results/tune/tuned_gains.json")
    'initial gains'
    """
    if init != "paper":
        return "initial gains"
    return "paper gains" if plant == PAPER_SCENARIO else "preset gains"


def _budget_text(c: dict) -> str:
    if "budget" not in c:  # an older summary
        return f"{c.get('budget_seconds_per_method', 0):.0f} s of search each"
    parts = []
    for stage, b in c["budget"].items():
        what = (f"{b['evals_per_method']:.0f} evaluations" if b.get("evals_per_method")
                else f"{b['seconds_per_method']:.0f} s")
        parts.append(f"{stage}: {', '.join(b['methods'])}, {what} of search each")
    rep = ("reproducible: an evaluation budget" if c.get("reproducible")
           else "a wall-clock budget: not reproducible across machines or loads")
    return "; ".join(parts) + f" ({rep})"


def _horizon_lines(summary: dict) -> list:
    h = summary.get("horizon_check")
    if not h or h.get("ratio") is None:
        return []
    return ["", "## Tracking after the training horizon", "",
            f"Test set, mean tracking MSE per DOF of the tuned gains over [settle, T_train] = "
            f"[{h['settle_time']:g}, {h['train_horizon']:g}] s and over [T_train, T] = "
            f"[{h['train_horizon']:g}, {h['validate_horizon']:g}] s ({h['used']} realizations "
            f"that did not fail): before {_fmt(h['before'])}, after {_fmt(h['after'])}, ratio "
            f"{_fmt(h['ratio'])}."]


def _failed(r: dict, which: str) -> str:
    d = r[f"{which}_diverged"]
    return f"{r.get(f'{which}_failed', d)} ({d} + {r.get(f'{which}_lost', 0)})"


def _fmt(v):
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def training_model(config: dict) -> str:
    """Where a run's training draws came from, when not from its uncertainty model as it is
    (``""``): the tuning config's ``train_uncertainty`` and/or ``train_scale``.

    >>> training_model({"train_scale": 1.0, "tuning_config": None})
    ''
    >>> training_model({"train_scale": 1.25, "tuning_config": {"train_uncertainty": {}}})
    "the config's train_uncertainty, every spread x1.25"
    """
    model = ("the config's train_uncertainty"
             if "train_uncertainty" in (config.get("tuning_config") or {}) else "")
    scale = config.get("train_scale", 1.0)
    if scale not in (None, 1.0):
        model = f"{model or 'the uncertainty model'}, every spread x{scale:g}"
    return model


def write_report(path, summary: dict, *, initial, tuned) -> None:
    """Write ``report.md`` of a tuning run from its ``summary.json`` content."""
    from vntsmc_jax import gains_to_dict

    c = summary["config"]
    gi, gt = gains_to_dict(initial), gains_to_dict(tuned)
    drawn = training_model(c)
    drawn = f", drawn from {drawn}" if drawn else ""
    lines = ["# Gain tuning report", "",
             f"Plant {c['plant']}, controller {c['controller']}; {c['train']} training "
             f"realizations ({c['train_horizon']:g} s{drawn}), {c['validate']} validation, "
             f"{c['test']} test and {c['stress']} stress realizations (every spread x"
             f"{c['stress_factor']:g}), {c['validate_horizon']:g} s; seed {c['seed']}. Methods "
             f"{', '.join(c['methods'])}; {_budget_text(c)} (compilation excluded, reported). "
             f"Total wall time {summary['wall_seconds']:.0f} s, peak RSS "
             f"{summary['peak_rss_mb']:.0f} MB.",
             "", f"**Lowest validation objective: `{summary['best_method']}`**, its gains are "
             "`tuned_gains.json` (each method's own: `gains_<method>.json`). Decisions used the "
             "validation set only; the test and stress sets were scored once, here.", "",
             "## Methods", "",
             "| method | gradient | train | validation | test | test failed (diverged + lost) "
             "| stress | stress failed (diverged + lost) | evaluations/s | compile [s] | stop | "
             "objective under "
             "σ = 0.05 log-gain perturbations (median / worst, training) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in summary["methods"].items():
        eps = r.get("evaluations_per_second")
        pert = r.get("perturbation")
        ptxt = (f"{pert['at_point']:.4g} → {pert['median']:.4g} / {pert['worst']:.4g}"
                if pert else "-")
        lines.append(
            f"| {name} | {'yes' if r['uses_gradient'] else 'no'} | {r['train']:.4g} | "
            f"{r['validation']:.4g} | {r['test_objective']:.4g} | {_failed(r, 'test')} | "
            f"{r['stress_objective']:.4g} | {_failed(r, 'stress')} | "
            f"{'-' if eps is None else f'{eps:.1f}'} | {r['compile_seconds']:.1f} | "
            f"{r['stop']} | {ptxt} |")
    lines += ["", "## Test and stress sets: presets and tuned gains", "",
              "Means over non-diverged realizations (objective: the risk over all of them).", "",
              "| gains | set | objective | tracking MSE | torque TV | p95 max abs(e) after "
              "settle | saturated fraction | failed (diverged + lost) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    rows = dict(summary["presets"])
    for name, r in summary["methods"].items():
        rows[f"tuned: {name}"] = {"test": r["test_metrics"], "stress": r["stress_metrics"]}
    for name, sc in rows.items():
        for which in ("test", "stress"):
            m = sc[which]
            lines.append(f"| {name} | {which} | {m['objective']:.4g} | {_fmt(m['mse'])} | "
                         f"{_fmt(m['tv'])} | {_fmt(m['max_err_p95'])} | {m['sat_frac']:.3f} | "
                         f"{m.get('failed', m['diverged'])} ({m['diverged']} + "
                         f"{m.get('lost', 0)})/{m['realizations']} |")
    lines += _horizon_lines(summary)
    lines += ["", "## Gains", "", "| gain | initial | tuned |", "| --- | --- | --- |"]
    for k in gt:
        if k not in ("controller", "schedule"):
            lines.append(f"| {k} | {gi.get(k)} | {_fmt(np.atleast_1d(gt[k]))} |")
    lines += ["", "Figures: `progress.png` (best validation objective against search time, "
              "one line per method), `nominal_before_after.png`, `test_bands.png`.", ""]
    Path(path).write_text("\n".join(lines))


#: Fixed margins of the job's figures (figure fractions) instead of ``tight_layout``, whose
#: measuring pass over every tick label took about as long as drawing the figure: the
#: layouts are known in advance (a title, tick labels of known kinds).
PROGRESS_MARGINS = dict(left=0.1, right=0.98, bottom=0.12, top=0.92)
NOMINAL_MARGINS = dict(left=0.07, right=0.985, bottom=0.08, top=0.9, hspace=0.3, wspace=0.2)
BANDS_MARGINS = dict(left=0.07, right=0.985, bottom=0.12, top=0.92, wspace=0.2)


def plot_progress(path, histories: dict, *, title: str = "", ax=None, x: str = "seconds"):
    """Best validation objective against search seconds (or ``x="evaluations"``: candidates
    scored), one line per method.

    ``histories``: ``{method: RunResult.history}``, or ``{method: [history, ...]}`` for
    several seeds (median line and the band between the other runs' extremes).
    """
    import matplotlib.pyplot as plt

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, hs in histories.items():
        hs = hs if isinstance(hs, list | tuple) else [hs]
        curves = []
        for h in hs:
            t = np.asarray(h.get(x, []), float)
            v = np.asarray([np.nan if x is None else x for x in h.get("best_validation", [])],
                           float)
            ok = np.isfinite(v)
            if ok.any():
                curves.append((t[ok], v[ok]))
        if not curves:
            continue
        end = max(c[0][-1] for c in curves)
        grid = np.linspace(0.0, end, 200)
        ys = np.array([np.interp(grid, t, v, left=np.nan) for t, v in curves])
        for i, (t, v) in enumerate(curves):  # hold the last value: step function
            idx = np.searchsorted(t, grid, side="right") - 1
            ys[i] = np.where(idx >= 0, v[np.clip(idx, 0, None)], np.nan)
        import warnings

        with warnings.catch_warnings():  # columns before a seed's first value are all NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(ys, axis=0) if len(ys) > 1 else ys[0]
            lo, hi = np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)
        # The median is drawn once every run has a validated point (before that it would
        # mix a changing set of runs); the band covers whatever runs exist.
        med = np.where(np.all(np.isfinite(ys), axis=0), med, np.nan)
        (line,) = ax.plot(grid, med, label=name, lw=1.6)
        if len(ys) > 1:
            ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("search time [s] (compilation excluded)" if x == "seconds"
                  else "candidates evaluated")
    ax.set_ylabel("best validation objective")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    if own:
        fig.subplots_adjust(**PROGRESS_MARGINS)
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return ax


def write_figures(out, *, nominal_before, nominal_after, bands, scenario,
                  initial: str = "initial gains") -> None:
    """Nominal tracking error and input before/after, and test-set error bands.

    Every degree of freedom of ``scenario`` is drawn, labelled with its DOF names and units;
    ``initial`` names the gains before tuning (:func:`initial_label`).
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    n = scenario.n
    names = scenario.dof_labels()
    xu = f" [{scenario.x1_unit}]" if scenario.x1_unit else ""
    uu = f" [{scenario.u_unit}]" if scenario.u_unit else ""
    lim = error_limit(scenario)
    fig, axs = plt.subplots(2, n, figsize=(5.5 * n, 6), sharex=True, squeeze=False)
    for j in range(n):
        for tr, lab, before in ((nominal_before, initial, True),
                                (nominal_after, "tuned", False)):
            t = np.asarray(tr.t)
            style = {"lw": 0.6, "alpha": 0.6} if before else {"lw": 1.4, "zorder": 3}
            axs[0, j].plot(t, np.asarray(tr.e)[:, j], label=lab, **style)
            axs[1, j].plot(t, np.asarray(tr.u)[:, j], label=lab, **style)
        if lim is not None:
            axs[0, j].set_ylim(-lim, lim)
        axs[0, j].set_title(f"{names[j]} tracking error{xu}" +
                            (" (clipped view)" if lim is not None else ""))
        axs[1, j].set_title(f"{names[j]} input{uu}")
        axs[1, j].set_xlabel("t [s]")
        for a in axs[:, j]:
            a.grid(alpha=0.3)
            a.legend(loc="upper right", fontsize=8)
    fig.suptitle("Nominal plant: initial gains vs tuned")
    fig.subplots_adjust(**NOMINAL_MARGINS)
    fig.savefig(out / "nominal_before_after.png", dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(1, n, figsize=(5.5 * n, 4), sharex=True, squeeze=False)
    axs = axs[0]
    for j in range(n):
        for lab, (t, e) in bands.items():
            ae = np.abs(np.asarray(e)[:, :, j])
            lo, med, hi = np.percentile(ae, [5, 50, 95], axis=0)
            axs[j].semilogy(t, np.maximum(med, 1e-6), label=f"{lab} median")
            axs[j].fill_between(t, np.maximum(lo, 1e-6), np.maximum(hi, 1e-6), alpha=0.25,
                                label=f"{lab} 5-95 %")
        axs[j].set_title(f"{names[j]}: |e| over test realizations{xu}")
        axs[j].set_xlabel("t [s]")
        axs[j].grid(True, which="both", alpha=0.3)
        axs[j].legend(fontsize=8)
    fig.subplots_adjust(**BANDS_MARGINS)
    fig.savefig(out / "test_bands.png", dpi=120)
    plt.close(fig)
