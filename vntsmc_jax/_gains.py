"""Controller gains as pytrees, their validation, and the public JSON format.

The gains are plain NamedTuples of arrays so they can be differentiated,
vmapped and fed to optax as they are.  ``p`` and ``q`` are stored as float
arrays holding odd integers; they are discrete and are never tuned.

JSON format (one list entry per DOF)::

    {"controller": "avntsmc", "p": [9, 9], "q": [5, 5], "lam": [...], "varsigma": [...],
     "d1": [...], "d2": [...], "d3": [...], "b1_0": [...], "b2_0": [...], "b3_0": [...]}
    {"controller": "ntsmc", "p": [9, 9], "q": [5, 5], "lam": [...], "varsigma": [...],
     "b1": 0.8, "b2": 1.8, "b3": 0.09}

Scheduled gains (:mod:`vntsmc_jax._schedule`) add an optional ``"schedule"`` object; the
other keys are the base gains ``g₀`` as above, and a file without it is a constant-gain file::

    "schedule": {"variable": "time", "knots": [0.0, 0.25, 0.5],
                 "weights": {"lam": [[0.69, 0.69], [0.35, 0.35], [0.0, 0.0]],
                             "b1": [-2.3, -1.1, 0.0]}}

``variable`` is ``"time"`` (default) or ``"error"``; ``knots`` (K,) strictly increasing;
``weights`` one entry per scheduled gain, K rows of n values (per-DOF gains) or K values
(the scalar NTSMC bounds): ``g(τ) = g₀ · exp(Σ_k w_k φ_k(τ))``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "AVNTSMCGains",
    "GainsError",
    "NTSMCGains",
    "avntsmc_gains",
    "gains_from_dict",
    "gains_to_dict",
    "load_gains",
    "ntsmc_gains",
    "save_gains",
    "validate_gains",
]

Array = jax.Array


class GainsError(ValueError):
    """Raised for gains that do not define a valid controller."""


class NTSMCGains(NamedTuple):
    """Gains of NTSMC, Theorem 1 / law (12) with smoothing (47)."""

    p: Array  # (n,) odd integers (as floats)
    q: Array  # (n,) odd integers, 1 < p/q < 2
    lam: Array  # (n,) λ_i > 0, surface (9)
    varsigma: Array  # (n,) ς_i > 0, boundary layer (47)
    b1: Array  # () bound Γ = b1 + b2 ||x1|| + b3 ||x2||^2, (6)
    b2: Array  # ()
    b3: Array  # ()


class AVNTSMCGains(NamedTuple):
    """Gains of the adaptive vector NTSMC, Theorem 2 / (30)-(35) with (47)."""

    p: Array  # (n,)
    q: Array  # (n,)
    lam: Array  # (n,)
    varsigma: Array  # (n,)
    d1: Array  # (n,) adaptation rates d_1,i >= 0, (33)
    d2: Array  # (n,) (34)
    d3: Array  # (n,) (35)
    b1_0: Array  # (n,) initial estimates b̂_1,i(0) >= 0
    b2_0: Array  # (n,)
    b3_0: Array  # (n,)


_VEC = ("p", "q", "lam", "varsigma")


def _vec(x, n: int | None, name: str) -> Array:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0 and n is not None:
        a = np.full((n,), float(a))
    if a.ndim != 1:
        raise GainsError(f"gain {name!r} must be a scalar or a 1-D list, got shape {a.shape}")
    return jnp.asarray(a)


def ntsmc_gains(p, q, lam, varsigma, b1, b2, b3, n: int | None = None) -> NTSMCGains:
    """Build and validate :class:`NTSMCGains`; scalars are broadcast to ``n`` DOF.

    >>> g = ntsmc_gains(9, 5, 1.0, 1e-3, 0.8, 1.8, 0.09, n=2)
    >>> g.lam.shape
    (2,)
    """
    g = NTSMCGains(
        *(_vec(v, n, k) for k, v in zip(_VEC, (p, q, lam, varsigma), strict=True)),
        *(jnp.asarray(float(v)) for v in (b1, b2, b3)),
    )
    validate_gains(g, n)
    return g


def avntsmc_gains(p, q, lam, varsigma, d1, d2, d3, b1_0, b2_0, b3_0, n: int | None = None):
    """Build and validate :class:`AVNTSMCGains`; scalars are broadcast to ``n`` DOF.

    >>> g = avntsmc_gains(9, 5, 1.0, 1e-3, 10, 17, 1e-3, 1, 1, 0.1, n=2)
    >>> g.d1.tolist()
    [10.0, 10.0]
    """
    names = AVNTSMCGains._fields
    vals = (p, q, lam, varsigma, d1, d2, d3, b1_0, b2_0, b3_0)
    g = AVNTSMCGains(*(_vec(v, n, k) for k, v in zip(names, vals, strict=True)))
    validate_gains(g, n)
    return g


def _is_concrete(tree) -> bool:
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


def validate_gains(gains, n: int | None = None, *, allow_unsmoothed: bool = False) -> None:
    """Raise :class:`GainsError` with a clear message if ``gains`` is invalid.

    Checks (SPEC 2, 9): ``p_i``, ``q_i`` positive odd integers with
    ``1 < p_i/q_i < 2``; ``λ_i > 0``; ``ς_i > 0`` (``>= 0`` if
    ``allow_unsmoothed``); rates and bounds ``>= 0`` and finite; every per-DOF
    array of shape ``(n,)``.  Traced (abstract) gains are not checked.  Scheduled gains:
    the base gains and the schedule (knots, fields, weight shapes and values).
    """
    from ._schedule import ScheduledGains, check_schedule  # builds on this module

    if isinstance(gains, ScheduledGains):
        validate_gains(gains.base, n, allow_unsmoothed=allow_unsmoothed)
        check_schedule(gains, n)
        return
    if not isinstance(gains, NTSMCGains | AVNTSMCGains):
        raise GainsError(f"expected NTSMCGains or AVNTSMCGains, got {type(gains).__name__}")
    if not _is_concrete(gains):
        return
    arrs = {k: np.asarray(v) for k, v in gains._asdict().items()}
    if n is None:
        n = arrs["lam"].shape[0] if arrs["lam"].ndim == 1 else None
    for k, a in arrs.items():
        scalar = isinstance(gains, NTSMCGains) and k in ("b1", "b2", "b3")
        want = () if scalar else (n,)
        if a.shape != want:
            raise GainsError(f"gain {k!r} has shape {a.shape}, expected {want} for n={n}")
        if not np.all(np.isfinite(a)):
            raise GainsError(f"gain {k!r} is not finite: {a.tolist()}")
    p, q = arrs["p"], arrs["q"]
    for name, a in (("p", p), ("q", q)):
        if np.any(a != np.round(a)) or np.any(a <= 0) or np.any(np.round(a) % 2 != 1):
            raise GainsError(f"{name} must be positive odd integers, got {a.tolist()}")
    r = p / q
    if np.any(r <= 1) or np.any(r >= 2):
        raise GainsError(f"p/q must lie in (1, 2) for a nonsingular surface, got {r.tolist()}")
    if np.any(arrs["lam"] <= 0):
        raise GainsError(f"lam (λ) must be > 0, got {arrs['lam'].tolist()}")
    vs = arrs["varsigma"]
    if np.any(vs < 0) or (not allow_unsmoothed and np.any(vs <= 0)):
        raise GainsError(
            f"varsigma (ς) must be > 0, got {vs.tolist()} "
            "(ς = 0 is the singular unsmoothed law; pass allow_unsmoothed=True to permit it)"
        )
    rest = [k for k in arrs if k not in _VEC]
    for k in rest:
        if np.any(arrs[k] < 0):
            raise GainsError(f"{k!r} must be >= 0, got {arrs[k].tolist()}")


def gains_to_dict(gains) -> dict:
    """The public JSON-able form of a gains pytree, scheduled or not (see module docs).

    >>> from vntsmc_jax import paper
    >>> gains_to_dict(paper.GAINS["NTSMC1"])["p"]
    [9, 9]
    """
    from ._schedule import ScheduledGains

    if isinstance(gains, ScheduledGains):
        sc = gains.schedule
        weights = {k: np.asarray(gains.weights[k], dtype=float).tolist() for k in sc.fields}
        return {**gains_to_dict(gains.base),
                "schedule": {"variable": sc.variable, "knots": list(sc.knots),
                             "weights": weights}}
    out: dict = {"controller": "ntsmc" if isinstance(gains, NTSMCGains) else "avntsmc"}
    for k, v in gains._asdict().items():
        a = np.asarray(v, dtype=float)
        if k in ("p", "q"):
            out[k] = [int(round(x)) for x in a.tolist()]
        else:
            out[k] = a.tolist()
    return out


def gains_from_dict(d: dict, n: int | None = None):
    """Parse the public JSON form into validated gains.

    Raises:
        GainsError: on a missing or unknown key, a wrong length or an invalid value.
    """
    if not isinstance(d, dict):
        raise GainsError(f"gains must be a JSON object, got {type(d).__name__}")
    kind = d.get("controller")
    cls = {"ntsmc": NTSMCGains, "avntsmc": AVNTSMCGains}.get(kind)
    if cls is None:
        raise GainsError(f"'controller' must be 'ntsmc' or 'avntsmc', got {kind!r}")
    fields = set(cls._fields)
    keys = set(d) - {"controller", "schedule"}
    missing, unknown = fields - keys, keys - fields
    if missing:
        raise GainsError(f"{kind} gains are missing keys {sorted(missing)}")
    if unknown:
        raise GainsError(f"{kind} gains have unknown keys {sorted(unknown)}")
    try:
        if cls is NTSMCGains:
            base = ntsmc_gains(*(d[k] for k in cls._fields), n=n)
        else:
            base = avntsmc_gains(*(d[k] for k in cls._fields), n=n)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, GainsError):
            raise
        raise GainsError(f"invalid {kind} gains: {exc}") from exc
    if "schedule" not in d:
        return base
    return _schedule_from_dict(base, d["schedule"], n)


_SCHEDULE_KEYS = ("variable", "knots", "weights")


def _schedule_from_dict(base, d, n: int | None):
    """:class:`~vntsmc_jax._schedule.ScheduledGains` from the ``"schedule"`` object."""
    from ._schedule import scheduled_gains

    if not isinstance(d, dict):
        raise GainsError(f"'schedule' must be a JSON object, got {type(d).__name__}")
    unknown = set(d) - set(_SCHEDULE_KEYS)
    if unknown:
        raise GainsError(f"'schedule' has unknown keys {sorted(unknown)}; "
                         f"expected {list(_SCHEDULE_KEYS)}")
    for key in ("knots", "weights"):
        if key not in d:
            raise GainsError(f"'schedule' is missing {key!r}")
    if not isinstance(d["knots"], list) or not d["knots"]:
        raise GainsError(f"schedule 'knots' must be a non-empty list, got {d['knots']!r}")
    if not isinstance(d["weights"], dict):
        raise GainsError("schedule 'weights' must be an object {gain: [[...], ...]}, got "
                         f"{type(d['weights']).__name__}")
    try:
        weights = {k: np.asarray(v, dtype=float) for k, v in d["weights"].items()}
    except (TypeError, ValueError) as exc:
        raise GainsError(f"schedule 'weights' must be lists of numbers: {exc}") from exc
    sg = scheduled_gains(base, d["knots"], tuple(weights), variable=d.get("variable", "time"),
                         weights=weights)
    validate_gains(sg, n)
    return sg


def save_gains(gains, path) -> None:
    """Write gains (scheduled or not) to ``path`` in the public JSON format."""
    Path(path).write_text(json.dumps(gains_to_dict(gains), indent=2) + "\n")


def load_gains(path, n: int | None = None):
    """Read gains from a JSON file in the public format (never a pickle).

    A file with a ``"schedule"`` object gives
    :class:`~vntsmc_jax._schedule.ScheduledGains`, one without it constant gains.
    """
    try:
        d = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise GainsError(f"{path}: not valid JSON ({exc})") from exc
    return gains_from_dict(d, n=n)
