"""Paper-style figures (matplotlib; imported lazily by the reports).

The backend is left to matplotlib (inline in Jupyter, Agg on a headless machine; the
``vntsmc`` command sets ``MPLBACKEND=Agg``), so importing this never hides a notebook's figures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["draw_varsigma_sweep", "plot_overview", "plot_run", "plot_varsigma_sweep"]

_JOINT_COLORS = ("tab:blue", "tab:red")


def plot_run(run: dict, title: str, path) -> Path:
    """Tracking errors (top) and applied torques (bottom) of one run, as in Figures 1-4.

    Args:
        run: dict with ``t (N,)``, ``e (N, 2)``, ``u (N, 2)`` (numpy arrays).
        title: figure title; path: PNG file.
    """
    t, e, u = run["t"], run["e"], run["u"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True, constrained_layout=True)
    for i in range(e.shape[1]):
        ax1.plot(t, e[:, i], color=_JOINT_COLORS[i % 2], lw=1.0, label=f"e{i + 1}")
        ax2.plot(t, u[:, i], color=_JOINT_COLORS[i % 2], lw=0.6, alpha=0.8, label=f"τ{i + 1}")
    ax1.axhline(0, color="k", lw=0.5)
    ax1.set_ylabel("tracking error (rad)")
    if np.max(np.abs(e)) > 2.0:
        ax1.set_ylim(-1.0, 1.0)
        ax1.text(0.99, 0.03, f"clipped view; max |e| = {np.max(np.abs(e)):.3g} rad",
                 transform=ax1.transAxes, ha="right", va="bottom", fontsize=8)
    ax1.legend(loc="upper right")
    ax1.set_title(title)
    ax2.set_ylabel("torque (N·m)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_overview(runs: dict, path) -> Path:
    """All controllers side by side: errors (top row) and torques (bottom row)."""
    names = list(runs)
    fig, axes = plt.subplots(2, len(names), figsize=(3.3 * len(names), 5.2), sharex=True,
                             constrained_layout=True, squeeze=False)
    for j, name in enumerate(names):
        r = runs[name]
        for i in range(r["e"].shape[1]):
            axes[0, j].plot(r["t"], r["e"][:, i], color=_JOINT_COLORS[i % 2], lw=0.9,
                            label=f"joint {i + 1}")
            axes[1, j].plot(r["t"], r["u"][:, i], color=_JOINT_COLORS[i % 2], lw=0.5)
        axes[0, j].set_title(name)
        axes[0, j].set_ylim(-1.0, 1.0)
        big = float(np.max(np.abs(r["e"])))
        if big > 1.0:
            axes[0, j].text(0.98, 0.03, f"max |e| = {big:.3g} rad", transform=axes[0, j].transAxes,
                            ha="right", fontsize=8)
        axes[1, j].set_xlabel("time (s)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("tracking error (rad)")
    axes[1, 0].set_ylabel("torque (N·m)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle("Paper's 2-DOF study, faithful laws (Ts = 0.5 ms, ±80 N·m)")
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _sweep_rows(report: dict):
    """The ς sweep ``[(ς, metrics)]`` (sorted, the paper's ς first) and the adaptation-rate
    variants ``[(label, ς, metrics)]`` of a reproduction report."""
    paper_vs = float(np.max(report["gains"]["AVNTSMC"]["varsigma"]))
    sweep = [(paper_vs, report["metrics"])]
    rates = []
    for v in report["variants"]:
        options = v.get("options") or {}
        if "d_scale" in options:
            vs = paper_vs if v["varsigma"] is None else float(v["varsigma"])
            rates.append((v["variant"], vs, v["metrics"]))
        elif not options and v["varsigma"] is not None:
            sweep.append((float(v["varsigma"]), v["metrics"]))
    return sorted(sweep, key=lambda r: r[0]), rates


def _log_or_note(ax, axis: str, note: str | None = None) -> bool:
    """A log scale on ``axis`` ("x" or "y") of ``ax`` if its lines hold a finite positive
    value there; otherwise the axis stays linear and the panel says why (``note``, or that
    there is nothing positive to draw).  Returns whether the axis is logarithmic."""
    values = np.concatenate([np.asarray(ln.get_xdata() if axis == "x" else ln.get_ydata(),
                                        dtype=float).ravel() for ln in ax.lines] or [[]])
    if np.any(np.isfinite(values) & (values > 0)):
        (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        return True
    if not np.any(np.isfinite(values)):
        (ax.set_xticks if axis == "x" else ax.set_yticks)([])  # no scale to read off
        note = note or "no values to draw"
    note = note or "no positive values: linear axis"
    ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            color="0.3", wrap=True)
    return False


def draw_varsigma_sweep(report: dict):
    """The figure of :func:`plot_varsigma_sweep` (returned, not saved).

    One line per controller over the swept ς (the paper's 0.001 and the report's
    "ς = …" variants, on a log axis); the AVNTSMC adaptation-rate variants ("rates d ÷ 10",
    …) are separate, individually labelled markers at their ς, not joined to any line.
    A panel with no finite positive value (the error after 1.5 s of runs shorter than
    1.5 s) keeps a linear axis and says so.
    """
    sweep, rates = _sweep_rows(report)
    names = [k for k in report["metrics"] if k in ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC")]
    horizon = report.get("horizon_s")
    ax1_note = (f"no error after 1.5 s: the runs last {horizon:g} s"
                if horizon is not None and horizon < 1.5 else None)
    xs = [vs for vs, _ in sweep]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    colors = {}
    for name in names:
        err = [max(m[name]["max_error_after_1_5s"]) for _, m in sweep]
        tv = [max(m[name]["torque_tv_per_s"]) for _, m in sweep]
        (line,) = ax1.plot(xs, err, "o-", label=name)
        ax2.plot(xs, tv, "o-", color=line.get_color(), label=name)
        colors[name] = line.get_color()
    for (label, vs, m), marker in zip(rates, ("s", "^", "D", "v", "P", "X"), strict=False):
        style = dict(ls="none", marker=marker, ms=8, mfc="none", mew=1.5,
                     color=colors.get("AVNTSMC", "k"), label=label)
        ax1.plot([vs], [max(m["AVNTSMC"]["max_error_after_1_5s"])], **style)
        ax2.plot([vs], [max(m["AVNTSMC"]["torque_tv_per_s"])], **style)
    labels = [f"{vs:g}" + ("\n(paper)" if i == 0 else "") for i, vs in enumerate(xs)]
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_xlim(min(xs) / 1.5, max(xs) * 1.5)  # also where no line has a finite point
        _log_or_note(ax, "y", ax1_note if ax is ax1 else None)
        ax.set_xticks(xs, labels)
        ax.minorticks_off()
        ax.set_xlabel("boundary layer ς (both joints)")
        ax.grid(alpha=0.3, which="both")
    ax1.set_ylabel("max |e| after 1.5 s (rad)")
    ax2.set_ylabel("torque total variation (N·m/s)")
    fig.legend(*ax1.get_legend_handles_labels(), loc="outside lower center", ncol=4,
               fontsize=8)
    fig.suptitle("Effect of the boundary layer ς (both joints, all controllers); "
                 "markers: AVNTSMC with slower adaptation")
    return fig


def plot_varsigma_sweep(report: dict, path) -> Path:
    """Tracking error after 1.5 s and chattering index against the boundary layer ς.

    Args:
        report: the dict of :func:`~vntsmc_cli.jobs.reproduce.run_reproduction` (with variants).
        path: PNG file.
    """
    fig = draw_varsigma_sweep(report)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
