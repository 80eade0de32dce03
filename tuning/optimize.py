"""The optimizer loop: optax Adam + clipping, a line search, validation, checkpoints, resume.

Per iteration: ``(loss, g) = problem.value_and_grad(θ)`` (one compiled function, fixed
shapes: it never recompiles after the first iteration); a non-finite loss or gradient
is logged and the update is skipped.  Otherwise the Adam update ``a = adam(clip(g))``
gives the direction, and one of two step rules applies:

* **line search** (default, ``line_search = K > 0``): the direction ``a / ||a||`` is
  tried at ``K`` step lengths ``r 2^j`` (``j = 2-K … 1``: from ``r/2^(K-2)`` to ``2r``)
  in *one* batched forward call (``problem.train_losses``); the best is taken if it
  lowers the training loss, and the trial radius follows it (``r`` ← the accepted
  length, doubled if it was the longest).  If none lowers the loss, θ stays, the Adam
  moments are reset (the next direction is the plain per-coordinate-normalized
  gradient at the same point, no new simulation) and ``r`` ← half the shortest trial.
  When ``r`` falls below ``min_radius`` no trial step along the gradient helps: the loop
  stops (a local minimum to this resolution).  Why: the closed-loop objective is
  piecewise smooth with cliffs (a realization switching regime moves the batch loss by
  ~1/B of a lost-tracking cost; measured on a 1-D scan of λ₂ at the widened gains: a
  smooth slope, then +3 in 0.05 log units), so a fixed learning rate either crawls
  (0.02: 0.8 log units in 40 steps) or jumps off a cliff (0.1);
* **plain Adam** (``line_search = 0``): ``θ ← θ + s · lr · a`` with the configured
  schedule; a step after which the training loss exceeds ``reject_factor`` × the
  previous loss is undone (θ and the Adam state return to the previous point and the
  same gradient is applied with ``s ← reject_shrink · s``, no extra simulation).

Every ``validate_every`` iterations the validation objective is computed; the best θ by
validation loss is kept, and training stops early after ``patience`` validations
without improvement.  A checkpoint (JSON, never pickle: θ, the optimizer state's
leaves, the best θ, the history) is written every ``checkpoint_every`` iterations and
``resume=True`` continues from it.  Ctrl-C writes the best gains so far and returns.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vntsmc_jax import save_gains

from .parameterization import raw_from_json, raw_to_json, to_gains

__all__ = ["TuneConfig", "TuneResult", "make_optimizer", "tune"]

CHECKPOINT = "checkpoint.json"


class TuneConfig(NamedTuple):
    """Optimizer loop settings."""

    steps: int = 40  # maximum iterations
    learning_rate: float = 0.02  # Adam step in θ (log-gain) units (0.1 measured unstable)
    schedule: str = "cosine"  # "constant" or "cosine" (decay to 10% over `steps`)
    clip: float = 1.0  # global-norm gradient clip
    validate_every: int = 5
    patience: int = 4  # validations without improvement before stopping (0: never stop)
    checkpoint_every: int = 5
    budget_seconds: float = math.inf  # wall-clock budget of the loop (last θ validated)
    reject_factor: float = 1.05  # a step that raises the training loss above this x the
    #                             previous one is undone and retried shorter (0: off)
    reject_shrink: float = 0.5  # step-length factor after each undone step
    line_search: int = 6  # trial step lengths per iteration (0: plain Adam steps)
    radius: float = 0.3  # first trial step length ||Δθ|| of the line search
    min_radius: float = 1e-3  # the line search stops below this trial radius


class TuneResult(NamedTuple):
    raw: dict  # best θ by validation loss
    gains: object  # the corresponding gains
    best_validation: float
    history: dict  # lists per key (see :func:`tune`)
    interrupted: bool
    skipped: int  # iterations whose update was skipped (non-finite)
    compiles: int  # compiled versions of the training step (1 after a normal run)


def make_optimizer(cfg: TuneConfig) -> optax.GradientTransformation:
    """``clip_by_global_norm(clip)`` then Adam.

    Plain steps use the configured learning rate and schedule; with the line search the
    update is only a direction (its length is searched), so the rate is 1.
    """
    if cfg.line_search:
        if cfg.line_search < 2 or not 0 < cfg.min_radius <= cfg.radius:
            raise ValueError("line_search needs >= 2 trial lengths and 0 < min_radius <= radius, "
                             f"got {cfg.line_search}, {cfg.min_radius}, {cfg.radius}")
        return optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adam(1.0))
    if cfg.schedule == "constant":
        lr = cfg.learning_rate
    elif cfg.schedule == "cosine":
        lr = optax.cosine_decay_schedule(cfg.learning_rate, max(cfg.steps, 1), alpha=0.1)
    else:
        raise ValueError(f"schedule must be 'constant' or 'cosine', got {cfg.schedule!r}")
    return optax.chain(optax.clip_by_global_norm(cfg.clip), optax.adam(lr))


def trial_lengths(radius: float, k: int) -> np.ndarray:
    """The line search's ``k`` step lengths around ``radius``: ``radius · 2^j``, j = 2-k … 1."""
    return radius * 2.0 ** np.arange(2 - k, 2)


def _finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree_util.tree_leaves(tree))


def _state_to_json(state) -> list:
    return [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(state)]


def _state_from_json(template, leaves: list):
    flat, tdef = jax.tree_util.tree_flatten(template)
    if len(flat) != len(leaves):
        raise ValueError("checkpoint optimizer state does not match this configuration")
    new = [jnp.asarray(np.asarray(v, dtype=np.asarray(t).dtype).reshape(np.shape(t)))
           for t, v in zip(flat, leaves, strict=True)]
    return jax.tree_util.tree_unflatten(tdef, new)


def _progress(i, steps, loss, terms, val, best, elapsed):
    """One progress line: redrawn in place on a terminal, one line per iteration in a log."""
    bar_w = 20
    done = int(bar_w * (i + 1) / max(steps, 1))
    t = " ".join(f"{k[:5]}={v:.3g}" for k, v in terms.items() if v)
    v = "" if val is None else f" val={val:.4g}"
    text = (f"[{'#' * done}{'.' * (bar_w - done)}] {i + 1}/{steps} loss={loss:.4g} "
            f"({t}){v} best={best:.4g} {elapsed:.0f}s")
    sys.stderr.write(f"\r{text}   " if sys.stderr.isatty() else text + "\n")
    sys.stderr.flush()


def _line_search(problem, raw, upd, loss, radius, k):
    """Try ``raw + l · upd/||upd||`` at :func:`trial_lengths`.

    Returns ``(θ, l, j, f)``: the best trial, its length, index and training loss, or
    ``(None, 0.0, j, f)`` when no trial lowers ``loss`` (``j = -1``: no usable direction).
    """
    leaves = jax.tree_util.tree_leaves(upd)
    norm = math.sqrt(sum(float(jnp.sum(jnp.square(u))) for u in leaves))
    if not (math.isfinite(norm) and norm > 0):
        return None, 0.0, -1, math.nan
    lengths = trial_lengths(radius, k)
    cands = {name: raw[name][None] + jnp.asarray(lengths).reshape((-1,) + (1,) * raw[name].ndim)
             * (upd[name] / norm)[None] for name in raw}
    fs = np.asarray(problem.train_losses(cands), dtype=float)
    fs = np.where(np.isfinite(fs), fs, np.inf)
    j = int(np.argmin(fs))
    if fs[j] < loss:
        return {name: cands[name][j] for name in raw}, float(lengths[j]), j, float(fs[j])
    return None, 0.0, j, float(fs[j])


def tune(problem, raw0: dict, cfg: TuneConfig = TuneConfig(), *, out: str | Path | None = None,
         resume: bool = False, callback: Callable | None = None, progress: bool = True):
    """Tune ``θ`` from ``raw0`` on ``problem`` (a :class:`~tuning.problem.TuningProblem`).

    Args:
        problem: the tuning problem (``value_and_grad``, ``raw_objective`` and, for the
            line search, ``train_losses``).
        raw0: initial θ (see :func:`~tuning.parameterization.to_raw`).
        cfg: :class:`TuneConfig`.
        out: folder for ``checkpoint.json`` and ``best_gains.json`` (``None``: none).
        resume: continue from ``out/checkpoint.json``.
        callback: ``callback(i, record)`` after each iteration (may raise KeyboardInterrupt).
        progress: print a progress line to stderr.

    Returns:
        :class:`TuneResult`; ``history`` holds per-iteration ``iteration``, ``loss`` (at
        the iterate before the step), each term, ``kept``, ``skipped``, ``rejected``,
        ``radius`` (line search: the accepted length, or 0), ``loss_after`` (line search:
        the training loss after the step), ``wall`` and, at
        validations, ``val_iteration``, ``val_loss``, ``val_<term>``, ``val_wall``;
        ``stop`` says why the loop ended.
    """
    opt = make_optimizer(cfg)
    ls = int(cfg.line_search)
    out = None if out is None else Path(out)
    raw = dict(raw0)
    state = opt.init(raw)
    hist: dict = {"iteration": [], "loss": [], "kept": [], "skipped": [], "rejected": [],
                  "radius": [], "wall": [], "val_iteration": [], "val_loss": [], "val_wall": []}
    best_raw, best_val, start, stale, wall0 = dict(raw), math.inf, 0, 0, 0.0
    scale, prev = 1.0, None  # plain Adam: step factor; (θ, Adam state, gradient, loss) last kept
    radius = float(cfg.radius)  # line search: the next trial radius
    if resume:
        if out is None or not (out / CHECKPOINT).exists():
            raise FileNotFoundError(f"no checkpoint to resume from in {out}")
        ck = json.loads((out / CHECKPOINT).read_text())
        if int(ck.get("line_search", 0)) != ls:
            raise ValueError(f"checkpoint was written with line_search={ck.get('line_search', 0)}"
                             f", this run has {ls}")
        raw = raw_from_json(problem.par, ck["raw"])
        best_raw = raw_from_json(problem.par, ck["best_raw"])
        state = _state_from_json(state, ck["opt_state"])
        best_val, start, stale = float(ck["best_validation"]), int(ck["iteration"]), ck["stale"]
        hist, wall0 = ck["history"], float(ck["wall"])
        scale = float(ck.get("scale", 1.0))
        radius = float(ck.get("radius", cfg.radius))
        if ck.get("prev") is not None:
            p = ck["prev"]
            prev = (raw_from_json(problem.par, p["raw"]), _state_from_json(state, p["state"]),
                    raw_from_json(problem.par, p["grad"]), float(p["loss"]))

    def save_checkpoint(i):
        if out is None:
            return
        out.mkdir(parents=True, exist_ok=True)
        ck = {"iteration": i, "raw": raw_to_json(raw), "best_raw": raw_to_json(best_raw),
              "best_validation": best_val if math.isfinite(best_val) else 1e300,
              "stale": stale, "opt_state": _state_to_json(state), "history": hist,
              "scale": scale, "radius": radius, "line_search": ls,
              "prev": None if prev is None else {
                  "raw": raw_to_json(prev[0]), "state": _state_to_json(prev[1]),
                  "grad": raw_to_json(prev[2]), "loss": prev[3]},
              "wall": wall0 + time.time() - t0}
        tmp = out / (CHECKPOINT + ".tmp")
        tmp.write_text(json.dumps(ck))
        tmp.replace(out / CHECKPOINT)

    def step(r, st, g, s):
        upd, st = opt.update(g, st, r)
        return optax.apply_updates(r, jax.tree_util.tree_map(lambda u: s * u, upd)), st

    last_val = {"moves": -1}
    moves = 0  # accepted updates so far (a rejected line search leaves θ where it was)

    def validate(i):
        nonlocal best_raw, best_val, stale
        if last_val["moves"] == moves:  # θ has not moved since the last validation
            v, terms = last_val["v"], last_val["terms"]
        else:
            v, terms, _ = problem.raw_objective(raw)
            last_val.update(moves=moves, v=v, terms=terms)
        hist["val_iteration"].append(i)
        hist["val_loss"].append(v)
        for k, x in terms.items():
            hist.setdefault("val_" + k, []).append(x)
        hist["val_wall"].append(wall0 + time.time() - t0)
        if math.isfinite(v) and v < best_val:
            best_raw, best_val, stale = dict(raw), v, 0
        else:
            stale += 1
        return v

    t0 = time.time()
    interrupted, skipped = False, int(sum(hist["skipped"])) if hist["skipped"] else 0
    stop = "steps"
    cached = None  # line search: the value and gradient at an unmoved θ
    try:
        if start == 0:
            validate(0)
        for i in range(start, cfg.steps):
            sv = cached if cached is not None else problem.value_and_grad(raw)
            cached = None
            loss = float(sv.loss)
            ok = math.isfinite(loss) and _finite(sv.grad)
            rejected, length, done, after = False, 0.0, False, loss
            if ok and ls:
                upd, new_state = opt.update(sv.grad, state, raw)
                cand, length, j, f = _line_search(problem, raw, upd, loss, radius, ls)
                if cand is not None:
                    raw, state, moves, after = cand, new_state, moves + 1, f
                    radius = length * (2.0 if j == ls - 1 else 1.0)
                else:
                    rejected = True
                    state = opt.init(raw)  # restart the moments from the plain gradient
                    radius = float(trial_lengths(radius, ls)[0]) / 2
                    cached = sv
                    done = radius < cfg.min_radius
                    if progress:
                        sys.stderr.write(f"\niteration {i + 1}: no trial step lowers the "
                                         f"training loss {loss:.4g} (best {f:.4g}); Adam moments "
                                         f"reset, trial radius {radius:.3g}\n")
            elif ok:
                rejected = bool(cfg.reject_factor and prev is not None
                                and loss > cfg.reject_factor * prev[3])
                if rejected:
                    scale *= cfg.reject_shrink
                    raw, state = step(prev[0], prev[1], prev[2], scale)
                    sys.stderr.write(f"\niteration {i + 1}: training loss {loss:.4g} > "
                                     f"{cfg.reject_factor:g} x {prev[3]:.4g}: step undone, "
                                     f"step length x{scale:g}\n")
                else:
                    prev = (raw, state, sv.grad, loss)
                    raw, state = step(raw, state, sv.grad, scale)
                moves += 1
            else:
                skipped += 1
                sys.stderr.write(f"\niteration {i + 1}: non-finite loss or gradient, skipped\n")
            terms = {k: float(v) for k, v in sv.terms.items()}
            hist["iteration"].append(i + 1)
            hist["loss"].append(loss if math.isfinite(loss) else None)
            for k, v in terms.items():
                hist.setdefault(k, []).append(v if math.isfinite(v) else None)
            hist["kept"].append(int(sv.kept))
            hist["skipped"].append(0 if ok else 1)
            hist["rejected"].append(int(rejected))
            hist["radius"].append(length)
            if ls:  # the training loss of the iterate after this step (the search computed it)
                hist.setdefault("loss_after", []).append(after if math.isfinite(after) else None)
            hist["wall"].append(wall0 + time.time() - t0)
            val = None
            out_of_time = wall0 + time.time() - t0 > cfg.budget_seconds
            last = i + 1 == cfg.steps or out_of_time or done
            if (i + 1) % cfg.validate_every == 0 or last:
                val = validate(i + 1)
            if (i + 1) % cfg.checkpoint_every == 0 or last:
                save_checkpoint(i + 1)
            if progress:
                _progress(i, cfg.steps, loss, terms, val, best_val, wall0 + time.time() - t0)
            if callback is not None:
                callback(i + 1, {"loss": loss, "terms": terms, "ok": ok})
            if done:
                stop = ("line search: no descent along the gradient at lengths >= "
                        f"{cfg.min_radius:g}")
                break
            if cfg.patience and stale >= cfg.patience:
                stop = f"patience: {cfg.patience} validations without improvement"
                break
            if out_of_time:
                stop = "budget"
                break
    except KeyboardInterrupt:
        interrupted = True
        stop = "interrupted"
        sys.stderr.write("\ninterrupted: writing the best gains so far\n")
    hist["stop"] = stop
    if progress and sys.stderr.isatty():
        sys.stderr.write("\n")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        save_gains(to_gains(problem.par, best_raw), out / "best_gains.json")
        save_checkpoint(len(hist["iteration"]))
    return TuneResult(best_raw, to_gains(problem.par, best_raw), best_val, hist, interrupted,
                      skipped, problem._vg._cache_size())
