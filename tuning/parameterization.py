"""Which gains are free, and the positive maps that keep every step a valid controller (SPEC 9).

A tuner works on an unconstrained vector ``θ`` (a dict of arrays, one entry per free gain)
and maps it to gains by construction:

    λ_i = φ(θ_λ,i) > 0,   ς_i = φ(θ_ς,i) > 0,   d_j,i = φ(θ_dj,i) >= 0,   b = φ(θ_b) >= 0

with ``φ = exp`` (``"log"``, the default: Adam's steps become relative changes, the
natural scale for gains spanning 1e-3 ... 1e2) or ``φ = softplus``.  ``p`` and ``q`` are
discrete and never free.  A gain held at exactly 0 cannot be a free positive variable:
it starts at :data:`ZERO_FLOOR` instead.

>>> from vntsmc_jax import paper
>>> par = parameterize(paper.GAINS["AVNTSMC"])
>>> par.free
('lam', 'varsigma', 'd1', 'd2', 'd3')
>>> g = to_gains(par, to_raw(par, paper.GAINS["AVNTSMC"]))
>>> [round(float(v), 6) for v in g.d1]
[10.0, 1.8]
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vntsmc_jax import AVNTSMCGains, GainsError, NTSMCGains

__all__ = [
    "DEFAULT_FREE",
    "MAPS",
    "OPTIONAL_FREE",
    "Parameterization",
    "ZERO_FLOOR",
    "parameterize",
    "to_gains",
    "to_raw",
]

Array = jax.Array
Raw = dict  # {gain name: (n,) or () unconstrained array}

MAPS = ("log", "softplus")
#: Value a free gain that is exactly 0 starts from (a positive map cannot reach 0).
ZERO_FLOOR = 1e-8

#: Free gains by default, per controller kind (the issue's choice).
DEFAULT_FREE = {
    "avntsmc": ("lam", "varsigma", "d1", "d2", "d3"),
    "ntsmc": ("lam", "varsigma", "b1", "b2", "b3"),
}
#: Further gains that may be freed.
OPTIONAL_FREE = {"avntsmc": ("b1_0", "b2_0", "b3_0"), "ntsmc": ()}


class Parameterization(NamedTuple):
    """A static description: the template gains, which fields are free and their map."""

    template: Any  # NTSMCGains | AVNTSMCGains, the values of the fixed gains
    free: tuple  # names of the free fields, in order
    maps: tuple  # one of MAPS per free field

    @property
    def kind(self) -> str:
        return "ntsmc" if isinstance(self.template, NTSMCGains) else "avntsmc"


def _forward(name: str, x: Array) -> Array:
    return jnp.exp(x) if name == "log" else jax.nn.softplus(x)


def _inverse(name: str, y: np.ndarray) -> np.ndarray:
    y = np.maximum(y, ZERO_FLOOR)
    return np.log(y) if name == "log" else y + np.log(-np.expm1(-y))


def parameterize(gains, free: tuple | list | None = None, map: str | dict = "log"):
    """Describe the free gains of ``gains``.

    Args:
        gains: :class:`~vntsmc_jax.NTSMCGains` or :class:`~vntsmc_jax.AVNTSMCGains`
            (the initial values and the fixed ones, including ``p``, ``q``).
        free: names of free fields (default :data:`DEFAULT_FREE` for the kind);
            ``p`` and ``q`` are never allowed.
        map: ``"log"`` or ``"softplus"`` for all, or a dict ``{name: map}``.

    Returns:
        A :class:`Parameterization`.

    Raises:
        GainsError: unknown or discrete field, unknown map.

    >>> from vntsmc_jax import paper
    >>> parameterize(paper.GAINS["NTSMC1"], free=["lam", "b1"]).free
    ('lam', 'b1')
    """
    if not isinstance(gains, NTSMCGains | AVNTSMCGains):
        raise GainsError(f"expected NTSMCGains or AVNTSMCGains, got {type(gains).__name__}")
    kind = "ntsmc" if isinstance(gains, NTSMCGains) else "avntsmc"
    free = tuple(DEFAULT_FREE[kind] if free is None else free)
    allowed = DEFAULT_FREE[kind] + OPTIONAL_FREE[kind]
    for k in free:
        if k in ("p", "q"):
            raise GainsError("p and q are discrete and stay fixed during gradient tuning (SPEC 9)")
        if k not in allowed:
            raise GainsError(f"{k!r} is not a tunable {kind} gain; choose from {list(allowed)}")
    if len(set(free)) != len(free) or not free:
        raise GainsError(f"free gains must be a non-empty list without repeats, got {list(free)}")
    maps = tuple((map.get(k, "log") if isinstance(map, dict) else map) for k in free)
    for m in maps:
        if m not in MAPS:
            raise GainsError(f"map must be one of {MAPS}, got {m!r}")
    if isinstance(map, dict) and set(map) - set(free):
        raise GainsError(f"map names gains that are not free: {sorted(set(map) - set(free))}")
    return Parameterization(gains, free, maps)


def to_raw(par: Parameterization, gains=None) -> Raw:
    """The unconstrained ``θ`` of ``gains`` (default: the template) — the inverse map."""
    gains = par.template if gains is None else gains
    return {k: jnp.asarray(_inverse(m, np.asarray(getattr(gains, k), dtype=float)))
            for k, m in zip(par.free, par.maps, strict=True)}


def to_gains(par: Parameterization, raw: Raw):
    """Gains from ``θ``: free fields through their positive map, the rest from the template.

    Differentiable in ``raw``; every output satisfies SPEC 9 by construction.
    """
    return par.template._replace(
        **{k: _forward(m, raw[k]) for k, m in zip(par.free, par.maps, strict=True)}
    )


def raw_to_json(raw: Raw) -> dict:
    """``θ`` as plain lists (for checkpoints)."""
    return {k: np.asarray(v, dtype=float).tolist() for k, v in raw.items()}


def raw_from_json(par: Parameterization, d: dict) -> Raw:
    """Inverse of :func:`raw_to_json`, checked against ``par``."""
    if set(d) != set(par.free):
        raise ValueError(f"checkpoint has free gains {sorted(d)}, expected {sorted(par.free)}")
    out = {}
    for k in par.free:
        a = np.asarray(d[k], dtype=float)
        want = np.shape(getattr(par.template, k))
        if a.shape != want or not np.all(np.isfinite(a)):
            raise ValueError(f"checkpoint gain {k!r}: shape {a.shape} (want {want}) or non-finite")
        out[k] = jnp.asarray(a)
    return out
