"""The figure of tuned gain schedules: each scheduled gain over time or the normalised error.

:func:`plot_schedules` draws ``g(τ) = g₀ exp(Σ_k w_k φ_k(τ))`` of
:class:`~vntsmc_jax.ScheduledGains` (evaluated by :func:`~vntsmc_jax.gains_at`), one panel
per scheduled gain family (λ, ς, d1, ... or the scalar NTSMC bounds), one line per DOF,
the knots marked, and constant reference gains (the start, constant tuned gains) as dashed
lines in the DOF's colour.  ``vntsmc tune --schedule K`` writes it as ``schedules.png``.

For a ``"time"`` schedule the axis is the time since the start; for ``"error"`` it is the
normalised error ``τ_i = |ε_i| / max(|ε_i(0)|, floor)``, which starts at 1 and converges to
0 (each DOF's gain follows its own τ_i; a scalar bound follows ``max_i τ_i``).
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax import ScheduledGains, base_gains, gains_at, is_scheduled

__all__ = ["SYMBOLS", "plot_schedules", "schedule_curves"]

#: How the gains are named on the figure.
SYMBOLS = {"lam": "λ", "varsigma": "ς", "d1": "d1", "d2": "d2", "d3": "d3", "b1": "b1",
           "b2": "b2", "b3": "b3"}


def schedule_curves(gains: ScheduledGains, tau) -> dict[str, np.ndarray]:
    """Each scheduled gain at the values ``tau`` (T,) of the scheduling variable.

    For an ``"error"`` schedule every DOF is evaluated at the same τ.

    Returns:
        ``{name: (T, n)}`` for per-DOF gains, ``{name: (T,)}`` for scalar bounds.

    >>> from vntsmc_jax import paper, scheduled_gains
    >>> sg = scheduled_gains(paper.GAINS["NTSMC1"], [0.0, 1.0], ["lam"],
    ...                      weights={"lam": [[0.0, 0.0], [1.0, 1.0]]})
    >>> [round(float(v), 3) for v in schedule_curves(sg, [0.0, 1.0])["lam"][:, 0]]
    [1.0, 2.718]
    """
    tau = jnp.asarray(tau, dtype=jnp.result_type(float))
    n = int(np.shape(gains.base.lam)[0])
    per_dof = gains.schedule.variable == "error"

    def curves(gains, tau):  # one program (eager, it would be a hundred small ones)
        def at(t):
            g = gains_at(gains, jnp.full((n,), t) if per_dof else t)
            return {k: getattr(g, k) for k in gains.schedule.fields}
        return jax.vmap(at)(tau)

    return {k: np.asarray(v) for k, v in jax.jit(curves)(gains, tau).items()}


def _axis(gains: ScheduledGains, horizon: float | None) -> tuple[np.ndarray, str]:
    knots = np.asarray(gains.schedule.knots, dtype=float)
    if gains.schedule.variable == "time":
        end = max(float(horizon or 0.0), 1.25 * float(knots[-1]), 1e-3)
        return np.linspace(0.0, end, 400), "time since the start t [s]"
    end = max(1.2, 1.1 * float(knots[-1]))
    return np.linspace(0.0, end, 400), "normalised error τ = |ε_i| / |ε_i(0)|"


def plot_schedules(gains: ScheduledGains, *, references: dict | None = None,
                   horizon: float | None = None, labels=None, path=None, title: str = ""):
    """Draw the scheduled gains of ``gains`` (module docs); save to ``path`` if given.

    Args:
        gains: the :class:`~vntsmc_jax.ScheduledGains` to draw.
        references: ``{label: constant gains}`` drawn as dashed lines (e.g. the start, the
            constant tuned gains); scheduled references are drawn at their base.
        horizon: end of a time axis [s] (default: 1.25 × the last knot).
        labels: DOF names (default ``DOF 1``, ``DOF 2``, ...).
        path: where to write the figure (PNG); then the figure is closed.
        title: figure title.

    Returns:
        The matplotlib figure.
    """
    import matplotlib.pyplot as plt

    if not is_scheduled(gains):
        raise TypeError(f"plot_schedules needs ScheduledGains, got {type(gains).__name__}")
    fields = [f for f in type(gains.base)._fields if f in gains.schedule.fields]  # law order
    tau, xlabel = _axis(gains, horizon)
    curves = schedule_curves(gains, tau)
    at_knots = schedule_curves(gains, gains.schedule.knots)
    n = int(np.shape(gains.base.lam)[0])
    labels = list(labels) if labels is not None else [f"DOF {i + 1}" for i in range(n)]
    cols = min(len(fields), 3)
    rows = math.ceil(len(fields) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = ("--", ":", "-.")
    for ax, name in zip(axs.flat, fields, strict=False):
        y, yk = curves[name], at_knots[name]
        scalar = y.ndim == 1
        for j in range(1 if scalar else n):
            c = colors[j % len(colors)]
            lab = "schedule" if scalar else labels[j]
            ax.plot(tau, y if scalar else y[:, j], color=c, lw=1.6, label=lab)
            ax.plot(gains.schedule.knots, yk if scalar else yk[:, j], "o", color=c, ms=3)
            for r, (rlab, ref) in enumerate((references or {}).items()):
                ref = base_gains(ref)
                v = np.asarray(getattr(ref, name), dtype=float)
                ax.axhline(float(v) if scalar else float(v[j]), color=c, lw=1.0,
                           ls=styles[r % len(styles)], alpha=0.8,
                           label=rlab if scalar else f"{labels[j]}: {rlab}")
        ax.set_yscale("log")
        ax.set_title(SYMBOLS.get(name, name))
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axs.flat)[len(fields):]:
        ax.set_visible(False)
    fig.suptitle(title or f"gain schedules on {gains.schedule.variable} "
                          f"({len(gains.schedule.knots)} knots)")
    # fixed margins, not tight_layout (vntsmc_cli.jobs.report.PROGRESS_MARGINS' note)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.08 if rows > 1 else 0.14,
                        top=0.9 if rows > 1 else 0.82, hspace=0.4, wspace=0.22)
    if path is not None:
        fig.savefig(Path(path), dpi=120)
        plt.close(fig)
    return fig
