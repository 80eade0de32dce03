"""Paper-style figures (matplotlib; imported lazily by the reports).

The backend is left to matplotlib (inline in Jupyter, Agg on a headless machine; the
``vntsmc`` command sets ``MPLBACKEND=Agg``), so importing this never hides a notebook's figures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_overview", "plot_run", "plot_varsigma_sweep"]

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


def plot_varsigma_sweep(report: dict, path) -> Path:
    """Tracking error after 1.5 s and chattering index against the boundary layer ς."""
    rows = [("0.001 (paper)", report["metrics"])]
    rows += [(f"{v['varsigma']:g}", v["metrics"]) for v in report["variants"] if v["varsigma"]]
    names = [k for k in report["metrics"] if k in ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC")]
    x = np.arange(len(rows))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for name in names:
        err = [max(m[name]["max_error_after_1_5s"]) for _, m in rows]
        tv = [max(m[name]["torque_tv_per_s"]) for _, m in rows]
        ax1.semilogy(x, err, "o-", label=name)
        ax2.semilogy(x, tv, "o-", label=name)
    for ax in (ax1, ax2):
        ax.set_xticks(x, [r[0] for r in rows], rotation=20)
        ax.set_xlabel("boundary layer ς")
        ax.grid(alpha=0.3, which="both")
    ax1.set_ylabel("max |e| after 1.5 s (rad)")
    ax2.set_ylabel("torque total variation (N·m/s)")
    ax1.legend(fontsize=8)
    fig.suptitle("Effect of the boundary layer ς (both joints, all controllers)")
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
