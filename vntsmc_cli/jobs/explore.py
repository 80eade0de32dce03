"""Helpers for interactive exploration (the notebooks): figures on given axes, spread sweeps.

Like :mod:`vntsmc_cli.jobs.reproduce_plots`, nothing here chooses a matplotlib backend;
unlike it, the functions write no files: they draw on axes they are given (or return a new
figure), so they render inline in Jupyter.

>>> from vntsmc_cli.jobs import explore
>>> explore.report_section("# R\\n## A\\ntext\\n## B\\nmore\\n", "A")
'## A\\ntext'
"""

from __future__ import annotations

import numpy as np

# The spread sweep of notebooks 02 and 03 (the library's, under the name they use).
from vntsmc_jax.uncertainty import scale_uncertainty as scale_uncertainty

__all__ = ["grouped_bars", "percentile_band", "plot_trajectory", "report_section",
           "scale_uncertainty"]

JOINT_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def report_section(markdown: str, heading: str) -> str:
    """The ``## heading`` section of a markdown report (up to the next ``## `` heading).

    Args:
        markdown: report text, e.g. ``report.md`` of
            :func:`~vntsmc_cli.jobs.reproduce.run_reproduction`.
        heading: the level-2 heading's text, without ``## ``.

    Returns:
        The section, heading line included, without trailing blank lines.

    Raises:
        KeyError: if the report has no such section.
    """
    lines = markdown.splitlines()
    try:
        start = lines.index(f"## {heading}")
    except ValueError:
        found = [ln[3:] for ln in lines if ln.startswith("## ")]
        raise KeyError(f"no section {heading!r} in the report; sections: {found}") from None
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")),
               len(lines))
    return "\n".join(lines[start:end]).rstrip()


def plot_trajectory(traj, *, title: str | None = None, axes=None, error_limit: float = 1.0):
    """Tracking error (top) and applied input (bottom) of one run, one line per DOF.

    Args:
        traj: a :class:`~vntsmc_jax.Trajectory` (``t (N,)``, ``e (N, n)``, ``u (N, n)``).
        title: figure title.
        axes: two matplotlib axes to draw on; ``None``: a new figure.
        error_limit: the error axis is clipped to ``±error_limit`` when the error exceeds it
            (the largest value is then written in the corner).

    Returns:
        The matplotlib figure.
    """
    import matplotlib.pyplot as plt

    t, e, u = (np.asarray(v) for v in (traj.t, traj.e, traj.u))
    if axes is None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True, constrained_layout=True)
    ax1, ax2 = axes
    for i in range(e.shape[1]):
        c = JOINT_COLORS[i % len(JOINT_COLORS)]
        ax1.plot(t, e[:, i], color=c, lw=1.0, label=f"e{i + 1}")
        ax2.plot(t, u[:, i], color=c, lw=0.6, alpha=0.8, label=f"u{i + 1}")
    big = float(np.max(np.abs(e)))
    if big > error_limit:
        ax1.set_ylim(-error_limit, error_limit)
        ax1.text(0.99, 0.03, f"clipped view; max |e| = {big:.3g}", transform=ax1.transAxes,
                 ha="right", va="bottom", fontsize=8)
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set_ylabel("tracking error")
    ax2.set_ylabel("input (saturated)")
    ax2.set_xlabel("time (s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    if title:
        ax1.set_title(title)
    return ax1.figure


def percentile_band(ax, t, y, *, color: str = "tab:blue", label: str | None = None,
                    outer=(5.0, 95.0), inner=(25.0, 75.0)):
    """Median line with shaded inner and outer percentile bands of a batch of curves.

    Args:
        ax: matplotlib axes.
        t: (N,) times.
        y: (B, N) one curve per realization.
        outer, inner: percentile pairs of the light and the darker band.

    Returns:
        ``(median (N,), (outer_lo, outer_hi), (inner_lo, inner_hi))``, each (N,).
    """
    t, y = np.asarray(t), np.asarray(y)
    if y.ndim != 2 or y.shape[1] != t.shape[0]:
        raise ValueError(f"y must be (B, {t.shape[0]}), got {y.shape}")
    lo_o, hi_o, lo_i, hi_i, med = np.percentile(y, [*outer, *inner, 50.0], axis=0)
    ax.fill_between(t, lo_o, hi_o, color=color, alpha=0.18, lw=0,
                    label=None if label is None else f"{label} {outer[0]:g}-{outer[1]:g} %")
    ax.fill_between(t, lo_i, hi_i, color=color, alpha=0.35, lw=0)
    ax.plot(t, med, color=color, lw=1.0, label=None if label is None else f"{label} median")
    return med, (lo_o, hi_o), (lo_i, hi_i)


def grouped_bars(ax, values: dict, *, log: bool = False, width: float = 0.8):
    """Bars of ``values[group][series]``: one cluster per group, one colour per series.

    Args:
        ax: matplotlib axes.
        values: ``{group: {series: number}}``; every group has the same series.
        log: logarithmic value axis.

    Returns:
        The list of bar containers, one per series.
    """
    groups = list(values)
    series = list(values[groups[0]]) if groups else []
    if any(list(values[g]) != series for g in groups):
        raise ValueError("every group must have the same series, in the same order")
    x = np.arange(len(groups))
    w = width / max(len(series), 1)
    bars = []
    for j, s in enumerate(series):
        h = [float(values[g][s]) for g in groups]
        bars.append(ax.bar(x + (j - (len(series) - 1) / 2) * w, h, w, label=s))
    ax.set_xticks(x, groups)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y", which="both")
    return bars
