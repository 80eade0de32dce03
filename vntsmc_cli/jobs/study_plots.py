"""Figures of a study: percentile bands over time and metric box plots (matplotlib).

The backend is left to matplotlib (``vntsmc``'s ``main`` sets ``MPLBACKEND=Agg``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_bands", "plot_metric_boxes"]

BOX_METRICS = (("rms_error_settled", "RMS error after settle [rad]", True),
               ("max_error_settled", "max |error| after settle [rad]", True),
               ("settle_time", "settle time [s]", False),
               ("peak_torque", "peak |torque| [N·m]", False),
               ("saturated_fraction", "saturated fraction", False),
               ("torque_variation", "torque variation [N·m/s]", True))


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _title(info) -> str:
    return (f"{info['scenario']}: {info['realizations']} realizations, seed {info['seed']}, "
            f"{info['horizon']:g} s")


def plot_bands(bands: dict, out: Path, info: dict) -> list[Path]:
    """Median and 5-95 % bands of |e_i(t)| (log scale) and u_i(t) per joint and controller."""
    plt = _plt()
    paths = []
    arm = info.get("scenario", "arm") == "arm"
    dof = "joint" if arm else "DOF"
    err_label = "|tracking error| [rad]" if arm else "|tracking error of x1|"
    for key, label, fname, log in (("abs_error", err_label, "error_bands.png", True),
                                   ("u", "torque [N·m]", "torque_bands.png", False)):
        n = next(iter(bands.values()))[key].shape[-1]
        fig, axes = plt.subplots(n, 1, figsize=(10, 3.2 * n), sharex=True, squeeze=False)
        for c, (name, b) in enumerate(bands.items()):
            ok = ~b["diverged"]
            v = b[key][ok] if ok.any() else b[key]
            lo, med, hi = np.percentile(v, [5, 50, 95], axis=0)
            color = f"C{c}"
            for i in range(n):
                ax = axes[i, 0]
                ax.fill_between(b["t"], lo[:, i], hi[:, i], color=color, alpha=0.2, lw=0)
                ax.plot(b["t"], med[:, i], color=color, lw=1.2, label=f"{name} (median, 5-95 %)")
        for i in range(n):
            ax = axes[i, 0]
            ax.set_ylabel(f"{dof} {i + 1}: {label}")
            ax.grid(alpha=0.3)
            if log:
                ax.set_yscale("log")
        axes[-1, 0].set_xlabel("time [s]")
        axes[0, 0].legend(fontsize=8, ncol=2, loc="upper right")
        s = next(iter(bands.values()))["abs_error"].shape[0]
        fig.suptitle(f"{_title(info)} (bands over {s} of them)")
        fig.tight_layout()
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_metric_boxes(metrics: dict, path: Path, info: dict) -> Path:
    """Box plots of the main metrics per controller and joint (non-diverged runs)."""
    plt = _plt()
    names = list(metrics)
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    for ax, (key, label, log) in zip(axes.flat, BOX_METRICS, strict=True):
        data, labels = [], []
        for name in names:
            m = metrics[name]
            ok = ~m["diverged"].astype(bool)
            v = m[key][ok]
            for i in range(v.shape[1]):
                d = v[:, i]
                data.append(np.maximum(d, 1e-12) if log else d)
                labels.append(f"{name}\nj{i + 1}")
        ax.boxplot(data, tick_labels=labels, showfliers=True, flierprops={"markersize": 2})
        ax.set_title(label, fontsize=10)
        ax.tick_params(axis="x", labelsize=7, labelrotation=45)
        ax.grid(alpha=0.3, axis="y")
        if log:
            ax.set_yscale("log")
    div = ", ".join(f"{n}: {int(metrics[n]['diverged'].sum())}" for n in names)
    fig.suptitle(f"{_title(info)}; diverged (excluded): {div}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
