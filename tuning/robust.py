"""Counterexample-guided tuning: search rounds alternate with attacks on the incumbent.

Round ``r`` of one stage of a tuning job (:func:`run_robust`):

1. **search**: the stage's methods run through the one driver
   (:func:`~tuning.driver.run_method`, the budget accounting of ``vntsmc tune``) from the
   incumbent, for the round's share of the budget, on the training set as it is now;
   decisions (the incumbent of each method, the best of the methods) on the Monte Carlo
   validation set only;
2. **attack**: ``plants`` worst-case searches (:func:`tuning.attack.run_attack`, each with
   its own seed and ``attack_evals / plants`` evaluations) over the uncertainty box at
   ``scale`` (default the stress set's, :data:`~tuning.defaults.STRESS_FACTOR`) on the
   validation horizon and settle time, each returning its worst plant ``z``;
3. if a plant fails (badness ``> 0``: lost tracking or diverged), the distinct plants found
   (at most ``plants``) are **added** to the training set as rows ``realization(box, z)``
   (:func:`~vntsmc_jax.uncertainty.realization`), and the next round starts.  If none
   fails (the round is ``clean``), what is left of the budget is not thrown away: one last
   round searches with all of it (less one attack) on the training set as it is (every
   plant added so far), and attacks its incumbent again; its plants, if it finds failing
   ones, are added too (they reach a later stage's training set) but no round follows.
   The loop ends after that round (``stop = "clean"`` if its attack was clean), after
   ``rounds`` rounds (``"rounds"``), or when the budget cannot pay for another search and
   attack (``"budget"``); ``clean_round`` is the first round whose attack was clean.

The training batch grows by up to ``plants`` rows a round, so each round compiles its own
training programs (one compile per round and shape; ``compile_seconds`` of each round is
recorded).  The validation, test and stress sets do not change: attack plants are training
data, and the test and stress sets are scored once, at the end, by the job.

**Budget.** The stage's budget is in the driver's units of the stage's *original* training
batch (``B0`` realizations on the training horizon ``T_train``; a candidate with its gradient
costs :data:`~tuning.defaults.GRAD_COST`).  A search round on ``B`` rows gets
``u · B0 / B`` evaluations of its own batch for ``u`` units, so a unit stays ``B0 · T_train``
realization-seconds.  An attack of ``E`` attack evaluations (rollouts of one realization on
the attack horizon ``T_a``; one with its gradient costs the attack's ``grad_cost``) is
charged ``E · T_a / (T_train · B0)`` units (:func:`attack_units`).  The first round's search
gets ``first_share`` of the budget (less the reserve for every round's attack); each later
round an equal share of what is left; the last round, and the round after a clean attack,
all that is left, less its attack.  Each search is followed by the attack reserved for it,
so the loop spends the stage's budget as a standard run does (a search may overrun its
share by less than half a query, the driver's rule, as a standard run's may), unless a
method stops early or the loop is interrupted.

Why the stress scale: the tuned gains of ``vntsmc tune`` rarely have a failing plant in the
training-scale box (the Monte Carlo test set of that box failed 0 of 64), so an attack
there would end the loop at once; the stress box (the stress set's model, spreads × 1.5)
is where failing plants are found, and a fresh attack there is the robustness check of
:func:`final_attack`.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax.uncertainty import describe, realization, uncertainty_box

from .attack import AttackOptions, attack_target, run_attack
from .defaults import STRESS_FACTOR
from .driver import RunResult, run_method
from .evaluator import ProblemEvaluator
from .methods import METHODS
from .run import _row, perturbation_degradation, score, stop_rule

__all__ = ["ROUND_SEED_STEP", "RobustOptions", "attack_plants", "attack_units", "final_attack",
           "run_robust", "stack_rows", "with_training"]

Log = Callable[[str], None]

#: Seed of round ``r``'s search: ``seed + ROUND_SEED_STEP · r``; its attacks use
#: ``seed + ROUND_SEED_STEP · r + 1 + j`` for plant ``j``.
ROUND_SEED_STEP = 7919
#: Two plants closer than this (largest coordinate difference in ``z``) count as one.
DISTINCT = 0.05
#: The search of a round is not started with fewer units than this.
MIN_SEARCH_UNITS = 4.0


class RobustOptions(NamedTuple):
    """Settings of the counterexample loop (module docs)."""

    rounds: int = 4  # at most this many search rounds
    plants: int = 2  # attacks per round (one worst plant each, distinct seeds)
    attack_evals: float = 512.0  # attack evaluations per round, shared by its attacks
    scale: float = STRESS_FACTOR  # the attacked box's scale (1.5: the stress set's)
    method: str = "gradient"  # attack method (tuning.attack.METHODS)
    first_share: float = 0.5  # share of the stage's budget for the first round's search

    def check(self) -> RobustOptions:
        """Raise ``ValueError`` for a setting out of range; returns ``self``."""
        from .attack import METHODS as ATTACKS

        for k in ("rounds", "plants"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"robust {k} must be an int >= 1, got {v!r}")
        for k in ("attack_evals", "scale"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"robust {k} must be a finite number > 0, got {v!r}")
        if self.attack_evals / self.plants < 1:
            raise ValueError(f"robust attack_evals ({self.attack_evals:g}) must give each of "
                             f"the {self.plants} attacks at least 1 evaluation")
        if self.method not in ATTACKS:
            raise ValueError(f"unknown attack method {self.method!r}; choose from "
                             f"{', '.join(ATTACKS)}")
        if not (0 < float(self.first_share) <= 1):
            raise ValueError(f"robust first_share must lie in (0, 1], got {self.first_share!r}")
        return self


def _rows(batch) -> int:
    return int(jax.tree_util.tree_leaves(batch)[0].shape[0])


def stack_rows(base, rows: list):
    """``base`` (a :class:`~vntsmc_jax.uncertainty.Realizations` batch) with ``rows`` (each a
    realization without batch axis, e.g. ``realization(box, z)``) appended, in order."""
    if not rows:
        return base
    extra = jax.tree.map(lambda *v: jnp.stack(v), *rows)
    def cat(a, b):
        if not jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            b = b.astype(a.dtype)
        return jnp.concatenate([a, b])

    return jax.tree.map(cat, base, extra)


def with_training(job: dict, train) -> dict:
    """A copy of ``job`` (:func:`tuning.run.setup`) whose problem trains on ``train``.

    The problem is a shallow copy with ``train`` replaced (its validation program is the
    job's: compiled once); the evaluator is new, on the job's evaluator's devices (its
    training programs take the batch's shape, so a new size compiles anew).
    """
    pb = copy.copy(job["problem"])
    pb.train = train
    return {**job, "problem": pb,
            "evaluator": ProblemEvaluator(pb, devices=job["evaluator"].devices)}


def attack_units(evals: float, *, attack_horizon: float, train_horizon: float,
                 train_rows: int) -> float:
    """Budget units (training-batch evaluations of ``train_rows`` realizations on
    ``train_horizon``) of ``evals`` attack evaluations on ``attack_horizon``.

    >>> attack_units(512, attack_horizon=4.0, train_horizon=2.0, train_rows=16)
    64.0
    """
    return float(evals) * float(attack_horizon) / (float(train_horizon) * int(train_rows))


def attack_plants(scenario, gains, box, *, evals: float, plants: int, seed: int,
                  method: str = "gradient", horizon: float | None = None,
                  settle_time: float | None = None, forward=None,
                  chunk: int | None = None) -> dict:
    """``plants`` attacks on ``gains`` over ``box`` (``evals`` shared equally; attack ``j``
    has seed ``seed + j``): their worst plants, distinct ones only, worst first.

    ``forward``: the forward rows' program (:attr:`tuning.attack.Target.forward`);
    ``chunk``: the forward batch (:class:`~tuning.attack.AttackOptions`; default its own).

    Returns ``{"worst_badness", "failed", "evals", "seconds", "attacks": [...], "plants":
    [{"z", "badness", "failed", "diverged", "seed", "coordinates"}, ...]}``
    (``coordinates``: :func:`~vntsmc_jax.uncertainty.describe` of the coordinates that
    moved, ``|z| > 0.5``, at most 8, largest first).
    """
    target = attack_target(scenario, gains, box, horizon=horizon, settle_time=settle_time,
                           forward=forward)
    options = AttackOptions() if chunk is None else AttackOptions(chunk=int(chunk))
    each = float(evals) / int(plants)
    found, attacks = [], []
    t0 = time.perf_counter()
    for j in range(int(plants)):
        res = run_attack(target, gains, method, budget_evals=each, seed=int(seed) + j,
                         options=options)
        attacks.append({"seed": int(seed) + j, "badness": res.badness, "failed": res.failed,
                        "diverged": res.diverged, "evals": res.evals,
                        "seconds": res.seconds, "first_failure": res.first_failure})
        found.append((res.badness, j, res))
    found.sort(key=lambda t: (-t[0], t[1]))
    kept = []
    for b, _, res in found:
        z = np.asarray(res.z, dtype=float)
        if any(np.max(np.abs(z - np.asarray(k["z"]))) < DISTINCT for k in kept):
            continue
        kept.append({"z": z.tolist(), "badness": float(b), "failed": bool(res.failed),
                     "diverged": bool(res.diverged), "seed": res.seed,
                     "coordinates": _moved(box, z)})
    worst = kept[0]["badness"] if kept else -math.inf
    return {"method": method, "scale": box.scale, "worst_badness": worst,
            "failed": bool(worst > 0), "evals": float(sum(a["evals"] for a in attacks)),
            "seconds": time.perf_counter() - t0, "attacks": attacks, "plants": kept}


def _moved(box, z, most: int = 8, above: float = 0.5) -> dict:
    """The named values of the coordinates of ``z`` farthest from the centre."""
    order = [i for i in np.argsort(-np.abs(z), kind="stable") if abs(z[i]) > above][:most]
    return describe(box, z, [box.names[i] for i in order])


def final_attack(scenario, gains, uncertainty, *, evals: float, seed: int,
                 scale: float = STRESS_FACTOR, horizon: float | None = None,
                 settle_time: float | None = None, method: str = "gradient",
                 forward=None, chunk: int | None = None) -> dict:
    """A short attack on the gains a job ships (its own budget, not the search's): one
    :func:`attack_plants` search of ``evals`` evaluations at ``scale``, seed ``seed``
    (``forward``, ``chunk``: as there)."""
    box = uncertainty_box(scenario, uncertainty, scale=scale)
    out = attack_plants(scenario, gains, box, evals=evals, plants=1, seed=seed, method=method,
                        horizon=horizon, settle_time=settle_time, forward=forward,
                        chunk=chunk)
    return {**out, "worst": out["plants"][0] if out["plants"] else None}


def _merge(results: list[RunResult], units: float) -> RunResult:
    """One method's rounds as one :class:`RunResult`: the last round's point and figures,
    counts and seconds summed, histories joined (evaluations and seconds made cumulative)."""
    last = results[-1]
    hist: dict = {k: [] for k in last.history}
    off = {"evaluations": 0.0, "seconds": 0.0, "wall": 0.0, "queries": 0.0}
    for r in results:
        for k, v in r.history.items():
            hist[k].extend(x + off[k] for x in v) if k in off else hist[k].extend(v)
        off["evaluations"] += r.evaluations
        off["queries"] += r.queries
        off["seconds"] += r.eval_seconds + r.method_seconds
        off["wall"] += r.wall_seconds
    total = {f: sum(getattr(r, f) for r in results)
             for f in ("evaluations", "queries", "gradient_evaluations", "compile_seconds",
                       "eval_seconds", "method_seconds", "validation_seconds", "wall_seconds",
                       "skipped", "restarts")}
    return last._replace(history=hist, units=units, **total)


def run_robust(job: dict, methods, theta0, *, budget_evals: float, seed: int,
               options: RobustOptions = RobustOptions(), prefix: str = "",
               progress: bool = False, log: Log | None = None, extra: tuple = (),
               robustness: bool = True,
               callback: Callable[[int, dict], None] | None = None
               ) -> tuple[dict, dict, dict]:
    """The counterexample loop on one stage of a tuning job (module docs).

    Args:
        job: :func:`tuning.run.setup`'s job of the stage.
        methods: method names (:data:`tuning.methods.METHODS`), sharing each round's search.
        theta0: the stage's start (flat θ).
        budget_evals: the stage's budget in units of its original training batch.
        seed: the job's seed.
        options: :class:`RobustOptions`.
        prefix: names the rows (``"schedule:"``).
        progress: the driver's meter; ``log``: a line per round (``None``: quiet).
        extra: plants already found (e.g. by an earlier stage): dicts with ``"z"`` and
            ``"scale"``, added to the training set before the first round.
        callback: ``callback(r, job_r)`` before round ``r``'s search, with the round's job
            (its ``problem.train`` is the round's training set).

    Returns ``({label: row}, {label: RunResult}, record)``: the rows and results of
    :func:`tuning.run.run_methods` (each method's last round, counts summed over rounds,
    scored once on the test and stress sets) and ``record`` (``rounds``: per round the
    search (``after_clean``: the round that spent what a clean attack left) and the attack,
    ``stop``, ``clean_round``, ``plants``: every plant in the training set, ``units``).
    """
    options = options.check()
    if not (math.isfinite(float(budget_evals)) and float(budget_evals) >= 1):
        raise ValueError(f"budget_evals must be a finite number >= 1, got {budget_evals!r}")
    names = tuple(methods)
    sc, pb0 = job["scenario"], job["problem"]
    base = pb0.train
    B0 = _rows(base)
    th = pb0.train_loop.num_steps * sc.sampling_period
    ta = pb0.eval_loop.num_steps * sc.sampling_period
    settle = float(pb0.weights.settle_time)
    box = uncertainty_box(sc, job["uncertainty"], scale=options.scale)
    boxes = {options.scale: box}
    cost = attack_units(options.attack_evals, attack_horizon=ta, train_horizon=th,
                        train_rows=B0)
    budget = float(budget_evals)
    if budget - cost < MIN_SEARCH_UNITS:
        raise ValueError(f"the robust loop: this stage's budget ({budget:g} units) cannot pay "
                         f"for one search of {MIN_SEARCH_UNITS:g} units and its attack "
                         f"({cost:g} units); raise the budget (or the stage's share of it) "
                         "or lower the attack's evaluations")
    plants = [dict(p) for p in extra]
    rows_added = []
    for p in plants:
        b = boxes.setdefault(p["scale"], uncertainty_box(sc, job["uncertainty"],
                                                         scale=p["scale"]))
        rows_added.append(realization(b, np.asarray(p["z"])))
    spent = 0.0
    rounds, per_method = [], {n: [] for n in names}
    theta = np.asarray(theta0, dtype=float)
    stop, clean = "rounds", None  # clean: the first round whose attack was clean
    cur = job
    for r in range(options.rounds):
        left, todo = budget - spent, options.rounds - r
        if clean is not None or todo == 1:  # after a clean attack, or the last round: all
            search = left - cost  # that is left, less its attack
        elif r == 0:  # the first search, with every round's attack reserved
            search = min(options.first_share * budget, left - todo * cost)
        else:  # an equal share of what is left, this and the later rounds' attacks reserved
            search = (left - todo * cost) / todo
        if search < MIN_SEARCH_UNITS:  # too little for every planned round: this one only
            search = left - cost
        if search < MIN_SEARCH_UNITS:
            stop = stop if clean is not None else "budget"
            break
        cur = job if not rows_added else with_training(job, stack_rows(base, rows_added))
        B = _rows(cur["problem"].train)
        ev = cur["evaluator"]
        if callback is not None:
            callback(r, cur)
        share = search / len(names) * B0 / B  # evaluations of this round's batch per method
        rseed = int(seed) + ROUND_SEED_STEP * r
        if log is not None:
            log(f"{prefix}round {r}: {search:.0f} units of search on {B} training "
                f"realizations ({B - B0} from attacks)")
        best_label, best_val, used = None, math.inf, 0.0
        searched = {}
        for name in names:
            settings = dict(job["cfg"].get("methods", {}).get(name, {}))
            ev.reset_usage()
            res = run_method(METHODS[name](**settings), ev, theta, budget_evals=share,
                             seed=rseed, restarts=True, progress=progress,
                             label=f"{prefix}{name} r{r}")
            per_method[name].append((res, B))
            used += res.units * B / B0
            searched[name] = {"validation": res.validation, "train": res.train,
                              "units": res.units * B / B0, "stop": res.stop,
                              "compile_seconds": ev.usage_compile_seconds()}
            if math.isfinite(res.validation) and res.validation < best_val:
                best_label, best_val = name, res.validation
            if res.interrupted:
                break
        spent += used
        if best_label is not None:
            theta = per_method[best_label][-1][0].theta
        rec = {"round": r, "train_rows": B, "added_rows": B - B0, "search_units": used,
               "methods": searched, "best_method": best_label, "validation": best_val,
               "after_clean": clean is not None}
        rounds.append(rec)
        if any(v[-1][0].interrupted for v in per_method.values() if v):
            stop = "interrupted"
            break
        # the attack was reserved when the search was planned: it runs even if the search
        # overran its share (by less than half a query, the driver's rule)
        gains = ev.gains(theta)
        att = attack_plants(sc, gains, box, evals=options.attack_evals,
                            plants=options.plants, seed=rseed + 1, method=options.method,
                            horizon=ta, settle_time=settle)
        spent += cost
        att["units"] = cost
        rec["attack"] = att
        if log is not None:
            log(f"{prefix}round {r}: attack at scale {options.scale:g} ({att['evals']:.0f} "
                f"evaluations): worst badness {att['worst_badness']:.3g}, "
                + ("a failing plant" if att["failed"] else "no failing plant"))
        last = clean is not None  # the round that spent what a clean attack left
        if not att["failed"]:
            stop, clean = "clean", r if clean is None else clean
            if last:
                break
            continue
        for p in att["plants"]:
            plants.append({"z": p["z"], "scale": options.scale, "round": r,
                           "badness": p["badness"], "coordinates": p["coordinates"]})
            rows_added.append(realization(box, np.asarray(p["z"])))
        rec["added"] = len(att["plants"])
        if last:  # its plants carry to a later stage; nothing is left to search on them
            stop = "budget"
            break
    # -- the stage's rows: each method's last round, counts over every round ---------------
    ev, pb = cur["evaluator"], job["problem"]
    rows, results = {}, {}
    for name in names:
        if not per_method[name]:
            continue
        label = f"{prefix}{name}"
        merged = _merge([x for x, _ in per_method[name]],
                        sum(x.units * b / B0 for x, b in per_method[name]))
        results[label] = merged
        scores = score(pb, ev.gains(merged.theta), job["splits"], ("test", "stress"))
        deg = perturbation_degradation(ev, merged.theta, seed=seed) if robustness else None
        rows[label] = _row(label, merged, scores, deg)
        rows[label]["stop_rule"] = (stop_rule(merged) + "; counterexample loop: "
                                    f"stopped on {stop} after {len(rounds)} round(s)")
        rows[label]["compile_seconds"] = float(sum(
            rd["methods"].get(name, {}).get("compile_seconds", 0.0) for rd in rounds))
        rows[label]["compile_seconds_paid"] = merged.compile_seconds
    record = {"rounds": rounds, "stop": stop, "clean_round": clean, "plants": plants,
              "units": spent,
              "budget_units": budget, "attack_units_per_round": cost,
              "options": options._asdict(), "train_rows": B0,
              "attack_horizon": ta, "train_horizon": th}
    return rows, results, record
