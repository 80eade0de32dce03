"""Report and figures of a tuning run (markdown + matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

__all__ = ["comparison_lines", "metric_row", "write_figures", "write_report"]


def metric_row(name: str, objective: float, m) -> dict:
    """Summary of validation metrics (B, ...) for the report table."""
    ok = np.asarray(m.diverged) < 0.5
    sel = lambda a: np.asarray(a)[ok] if ok.any() else np.asarray(a)  # noqa: E731
    return {
        "name": name, "objective": objective,
        "mse": sel(m.mse_settled).mean(0).tolist(),
        "tv": sel(m.torque_variation).mean(0).tolist(),
        "max_err_p95": np.percentile(sel(m.max_error_settled), 95, axis=0).tolist(),
        "sat_frac": float(sel(m.saturated_fraction).mean()), "diverged": int((~ok).sum()),
        "realizations": int(ok.size),
    }


def _fmt(v):
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def write_report(path, *, initial, tuned, rows, comparison, config, wall) -> None:
    """Write ``report.md``."""
    from vntsmc_jax import gains_to_dict

    gi, gt = gains_to_dict(initial), gains_to_dict(tuned)
    lines = ["# Gain tuning report", "",
             f"Controller: {gt['controller']}; plant: {config['plant']}; "
             f"{config['train']} training realizations ({config['train_horizon']} s), "
             f"{config['validate']} validation realizations ({config['validate_horizon']} s), "
             f"seed {config['seed']}. Total wall time {wall:.0f} s.", "",
             "## Gains", "", "| gain | initial | tuned |", "| --- | --- | --- |"]
    for k in gt:
        if k != "controller":
            lines.append(f"| {k} | {gi[k]} | {_fmt(np.atleast_1d(gt[k]))} |")
    lines += ["", "## Validation (realizations never seen in training)", "",
              "Means over non-diverged realizations; objective = risk of the weighted sum "
              "(lower is better).", "",
              "| controller | objective | tracking MSE [rad²] | torque TV [N·m/s] | "
              "p95 max abs(e) after settle [rad] | saturated fraction | diverged |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['objective']:.4g} | {_fmt(r['mse'])} | {_fmt(r['tv'])} "
                     f"| {_fmt(r['max_err_p95'])} | {r['sat_frac']:.3f} | "
                     f"{r['diverged']}/{r['realizations']} |")
    c = comparison
    lines += ["", "## Gradient vs gradient-free baselines at equal wall time", ""]
    lines += comparison_lines(c)
    lines += ["",
              "Figures: `loss_curves.png`, `nominal_before_after.png`, `validation_bands.png`.",
              ""]
    Path(path).write_text("\n".join(lines))


def comparison_lines(c: dict) -> list:
    """Plain statements of the gradient-vs-baseline comparison (report and CLI)."""
    wv = c.get("widened_validation", float("nan"))
    stop = f"; stopped on {c['gradient_stop']}" if c.get("gradient_stop") else ""
    out = [f"- Gradient tuner: ς widening ({c.get('widening_wall', float('nan')):.0f} s, "
           f"forward only) then gradient descent (Adam direction, line search; "
           f"{c.get('adam_iterations', 0)} iterations, {c.get('adam_wall', float('nan')):.0f} s"
           f"{stop}): validation objective {c['gradient_validation']:.4g}; after the widening "
           f"alone {wv:.4g}."]
    if "fair_baseline_validation" in c:
        fv = c["fair_baseline_validation"]
        out.append(f"- Fair baseline (same start as the gradient: the widened gains; the "
                   f"gradient's wall time): random search, {c['fair_baseline_evaluations']} "
                   f"evaluations in {c['fair_baseline_wall']:.0f} s: validation objective "
                   f"{fv:.4g}.")
        gv = c["gradient_validation"]
        if gv < fv:
            out.append(f"- The gradient beats the fair baseline: {gv:.4g} < {fv:.4g} "
                       f"({100 * (fv - gv) / fv:.1f} % lower objective).")
        else:
            out.append(f"- The gradient does NOT beat the fair baseline: {gv:.4g} >= {fv:.4g}. "
                       "Gradient descent stops where a step along the gradient meets a cliff "
                       "of the objective (a realization changing regime), which random steps "
                       "jump over.")
    out.append(f"- Paper-start baseline (random search from the initial gains, no widening, "
               f"the whole gradient stage's wall time): {c['baseline_evaluations']} evaluations "
               f"in {c['baseline_wall']:.0f} s: validation objective "
               f"{c['baseline_validation']:.4g}.")
    if c.get("best_gains_file"):
        out.append(f"- Lowest validation objective of this run: {c['best_method']} "
                   f"(`{c['best_gains_file']}`).")
    return out


def write_figures(out, history, *, nominal_before, nominal_after, bands, scenario) -> None:
    """Loss curves, nominal tracking error/torque before/after, validation error bands.

    Every degree of freedom of ``scenario`` is drawn, labelled with its DOF names and units.
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.2))
    it = history["iteration"]
    nan = lambda xs: [np.nan if v is None else v for v in xs]  # noqa: E731
    ax.semilogy(it, nan(history["loss"]), label="training")
    ax.semilogy(history["val_iteration"], history["val_loss"], "o-", label="validation")
    ax.set_xlabel("gradient iteration")
    ax.set_ylabel("objective")
    ax.set_title("Gradient descent after the ς widening")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    w0 = float(history.get("widening_wall", 0.0))
    loss = nan(history["loss"])
    if history.get("loss_after") and loss:
        # θ_0 from the end of the widening; each later iterate from the end of its step.
        bx.step(np.r_[w0, w0 + np.asarray(history["wall"])], [loss[0]] +
                nan(history["loss_after"]), where="post",
                label="widening, then gradient (training batch)")
    else:
        bx.semilogy(w0 + np.asarray(history["wall"]), loss,
                    label="widening, then gradient (training batch)")

    def searched(h, offset, label):
        end = h.get("end", h["wall"][-1])
        bx.step(offset + np.r_[h["wall"], end], h["train"] + h["train"][-1:], where="post",
                label=label)

    if history.get("fair_baseline"):
        searched(history["fair_baseline"], w0,
                 "fair baseline: widening, then random search (best so far)")
    if history.get("baseline"):
        searched(history["baseline"], 0.0,
                 "paper-start baseline: random search only (best so far)")
    bx.set_yscale("log")
    if w0:
        bx.axvline(w0, color="0.5", lw=0.8, ls=":")
    bx.set_xlabel("wall time since the start [s] (compilation included; dotted: widening done)")
    bx.set_ylabel("training objective")
    bx.set_title("Gradient vs random search at equal time")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "loss_curves.png", dpi=120)
    plt.close(fig)

    n = scenario.n
    names = scenario.dof_labels()
    xu = f" [{scenario.x1_unit}]" if scenario.x1_unit else ""
    uu = f" [{scenario.u_unit}]" if scenario.u_unit else ""
    lim = scenario.error_limit
    fig, axs = plt.subplots(2, n, figsize=(5.5 * n, 6), sharex=True, squeeze=False)
    for j in range(n):
        for tr, lab in ((nominal_before, "paper gains"), (nominal_after, "tuned")):
            t = np.asarray(tr.t)
            before = lab == "paper gains"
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
    fig.tight_layout()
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
        axs[j].set_title(f"{names[j]}: |e| over validation realizations{xu}")
        axs[j].set_xlabel("t [s]")
        axs[j].grid(True, which="both", alpha=0.3)
        axs[j].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "validation_bands.png", dpi=120)
    plt.close(fig)


def trajectories(loop, gains, batch):
    """Recorded trajectories of a batch (for bands); ``loop`` should decimate records."""
    f = jax.jit(jax.vmap(lambda r: loop.rollout(gains, r.true_params, r.model_params, r.x0,
                                                 r.disturbance_params, r.measurement_params)))
    return f(batch)
