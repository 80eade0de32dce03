"""NTSMC (Theorem 1) and adaptive vector NTSMC (Theorem 2) for n-order plants.

``docs/equations.md`` §3-5.

A controller is a pair of pure functions, like optax's ``GradientTransformation``::

    state = controller.init(gains)
    u, state, info = controller.step(gains, state, x, ref, model_params, dt)

Static choices (the plant, the matrix norm, the Coriolis argument, the
computational path) live in the constructor's closure; gains, state, the
measured state, the reference sample and the model parameters are arguments,
so they can be differentiated and vmapped.

Both laws share the sliding surface (9) and the nominal part of the control

    w = robust + J1 f1 + J2 f2_0 + Υ⁻¹ Λ⁻¹ sig(ε', 2 - r) - x1d''
    u = -(J2 G_0)⁻¹ w

and differ only in the robust term: ``Ψ ||s|| ||D J2|| Γ`` (12) for NTSMC,
``κ Γ̂ ||s|| ||D|| ||J2||`` (30) with adaptation (33)-(35) for AVNTSMC.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ._gains import AVNTSMCGains, NTSMCGains
from ._linalg import MATRIX_NORMS, diag_norm, matrix_norm, safe_norm
from ._plant import Plant, PlantState
from ._powers import abs_pow, sig
from ._programs import base_gains, law_of, schedule_of
from ._reference import ReferenceSample
from ._schedule import scheduled
from ._surrogate import boundary_layer, check_width, surface_powers

__all__ = ["Controller", "ControllerState", "LawInfo", "avntsmc", "controller_for", "ntsmc",
           "sliding_surface"]

Array = jax.Array

CORIOLIS_VELOCITIES = ("measured", "desired")
STRUCTURES = ("auto", "general")


class ControllerState(NamedTuple):
    """Controller memory: the (adaptive) bound coefficients."""

    b_hat: Array  # (3, n) rows b̂1, b̂2, b̂3; constant for NTSMC


class LawInfo(NamedTuple):
    """Intermediate quantities of one evaluation of a law, for recording."""

    e: Array  # (n,) tracking error ε = x1 - x1d (10)
    de: Array  # (n,) ε' = f1 - x1d'
    s: Array  # (n,) sliding variable (9)
    bound: Array  # (n,) uncertainty bound used: Γ (broadcast) or Γ̂_i (32)


class Controller(NamedTuple):
    """``init(gains) -> state``; ``step(gains, state, x, ref, model, dt) -> (u, state, info)``."""

    init: Callable[[Any], ControllerState]
    step: Callable[..., tuple[Array, ControllerState, LawInfo]]
    kind: str
    name: str


class Surface(NamedTuple):
    s: Array  # (n,) sliding variable (9)
    xi: Array  # (n,) ξ_i = |ε'_i|^(r_i - 1), D = diag(ξ) (13)
    psi: Array  # (n,) Ψ_i of (47)
    nominal: Array  # (n,) Υ⁻¹ Λ⁻¹ sig(ε', 2 - r)
    r: Array  # (n,) p/q


def sliding_surface(gains, e: Array, de: Array, grad_eps: float = 0.0,
                    surrogate_width: float = 0.0) -> Surface:
    """Sliding variable (9), ``ξ`` (13), smoothed ``Ψ`` (47) and the nominal term of (12).

    Args:
        gains: :class:`NTSMCGains` or :class:`AVNTSMCGains`.
        e: (n,) tracking error; de: (n,) its derivative.
        grad_eps: gradient-only smoothing of the fractional powers (0: exact).
        surrogate_width: straight-through surrogate derivatives of the powers and of ``Ψ``
            (:mod:`vntsmc_jax._surrogate`; exact values; 0: exact derivatives).
    """
    r = gains.p / gains.q
    if grad_eps and grad_eps > 0:
        sig_r, xi, sig_2r = sig(de, r, grad_eps), abs_pow(de, r - 1.0, grad_eps), sig(de, 2.0 - r,
                                                                                      grad_eps)
    elif surrogate_width:
        sig_r, xi, sig_2r = surface_powers(_surface_powers, de, r, surrogate_width)
    else:
        sig_r, xi, sig_2r = _surface_powers(de, r)
    s = e + gains.lam * sig_r
    sx = s * xi
    if surrogate_width:
        psi = boundary_layer(sx, gains.varsigma, surrogate_width)
    else:
        psi = sx / (jnp.abs(sx) + gains.varsigma) ** 2
    nominal = sig_2r / (r * gains.lam)
    return Surface(s, xi, psi, nominal, r)


def _surface_powers(de: Array, r: Array) -> tuple[Array, Array, Array]:
    """``sig(ε', r)``, ``|ε'|^(r-1)``, ``sig(ε', 2-r)`` from one ``log|ε'|`` (docs/equations.md §2).

    Equal to :func:`sig`/:func:`abs_pow` to round-off (``exp(a log x)`` instead of three
    ``pow`` calls, about 6x cheaper in the rollout's hot path), with the same safe
    double-``where`` at ``ε' = 0`` (value 0, gradient 0).
    """
    ax = jnp.abs(de)
    nonzero = ax > 0
    log_ax = jnp.log(jnp.where(nonzero, ax, jnp.ones_like(ax)))
    zero = jnp.zeros_like(ax)
    sign = jnp.sign(de)
    pw = lambda a: jnp.where(nonzero, jnp.exp(a * log_ax), zero)  # noqa: E731
    return sign * pw(r), pw(r - 1.0), sign * pw(2.0 - r)


def _make_law(plant: Plant, robust_fn, *, norm: str, coriolis_velocity: str, structure: str,
              grad_eps: float, surrogate_width: float):
    """Shared skeleton of (12) and (30): everything but the robust term."""
    surrogate_width = check_width(surrogate_width)
    if surrogate_width and grad_eps:
        raise ValueError("grad_eps and surrogate_width are two smoothings of the same powers; "
                         "give one")
    if norm not in MATRIX_NORMS:
        raise ValueError(f"norm must be one of {MATRIX_NORMS}, got {norm!r}")
    if coriolis_velocity not in CORIOLIS_VELOCITIES:
        raise ValueError(
            f"coriolis_velocity must be one of {CORIOLIS_VELOCITIES}, got {coriolis_velocity!r}"
        )
    if structure not in STRUCTURES:
        raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
    mech = plant.mechanical
    if coriolis_velocity == "desired" and mech is None:
        raise ValueError("coriolis_velocity='desired' needs a plant with a Mechanical structure")
    fast = structure == "auto" and mech is not None
    eye_norm = 1.0 if norm == "2" else math.sqrt(plant.n)

    def law(gains, b_hat, x: PlantState, ref: ReferenceSample, model):
        x1, x2 = x
        norm_x1, norm_x2 = safe_norm(x1), safe_norm(x2)
        e = x1 - ref.x1d
        if fast:
            # Mechanical plant: f1 = x2, J1 = 0, J2 = I, G0 = M0⁻¹, so u = -M0 w
            # with M0 f2_0 = -(C0 v + D0 v + g0): no inverse is formed.
            de = x2 - ref.dx1d
            surf = sliding_surface(gains, e, de, grad_eps, surrogate_width)
            norms = (diag_norm(surf.xi, norm), diag_norm(surf.xi, norm), eye_norm)
            robust, bound = robust_fn(gains, b_hat, surf, norms, norm_x1, norm_x2)
            v = x2 if coriolis_velocity == "measured" else ref.dx1d
            M0, bias = mech.mass_and_bias(model, x1, x2, v)
            u = -M0 @ (robust + surf.nominal - ref.ddx1d) + bias
        else:
            f1 = plant.f1(model, x1, x2)
            de = f1 - ref.dx1d
            surf = sliding_surface(gains, e, de, grad_eps, surrogate_width)
            J1, J2 = plant.jacobians(model, x1, x2, autodiff=structure == "general")
            norms = (
                matrix_norm(surf.xi[:, None] * J2, norm),
                diag_norm(surf.xi, norm),
                matrix_norm(J2, norm),
            )
            robust, bound = robust_fn(gains, b_hat, surf, norms, norm_x1, norm_x2)
            if coriolis_velocity == "desired":
                f20 = -mech.solve(mech.mass(model, x1), mech.bias(model, x1, x2, ref.dx1d))
            else:
                f20 = plant.f2(model, x1, x2)
            w = robust + J1 @ f1 + J2 @ f20 + surf.nominal - ref.ddx1d
            u = -jnp.linalg.solve(J2 @ plant.G(model, x1, x2), w)
        return u, surf, norms, bound, e, de, norm_x1, norm_x2

    return law


def ntsmc(plant: Plant, *, norm: str = "2", coriolis_velocity: str = "measured",
          structure: str = "auto", grad_eps: float = 0.0, surrogate_width: float = 0.0,
          name: str = "NTSMC") -> Controller:
    """NTSMC, Theorem 1: law (12) with the boundary layer of Remark 6 (47).

    ``Γ = b1 + b2 ||x1|| + b3 ||x2||²`` and ``w = Ψ ||s|| ||D J2|| Γ + ...``.

    Args:
        plant: the plant the controller is written for (its model is an argument of ``step``).
        norm: matrix norm of ``||D J2||``: ``"2"`` (largest singular value, default) or ``"fro"``.
        coriolis_velocity: ``"measured"`` (default, ``C0(q, q') q'``) or the paper's literal
            ``"desired"`` (``C0(q, q') q_d'`` in (50)); mechanical plants only.
        structure: ``"auto"`` uses a plant's mechanical closed form ``u = -M0 w``;
            ``"general"`` forces the n-order path (autodiff Jacobians, linear solve).
        grad_eps: gradient-only smoothing of the fractional powers; 0 (exact) by default.
        surrogate_width: straight-through surrogate derivatives of the fractional powers
            (absolute width) and of the boundary layer ``Ψ`` (width relative to ``ς``), with
            exact values (:mod:`vntsmc_jax._surrogate`); 0 (exact) by default, exclusive
            with ``grad_eps``.
        name: a label.

    Returns:
        A :class:`Controller`; gains are :class:`NTSMCGains`.

    >>> from vntsmc_jax.plants import two_link_arm
    >>> ntsmc(two_link_arm()).kind
    'ntsmc'
    """

    def robust(gains: NTSMCGains, b_hat, surf, norms, norm_x1, norm_x2):
        del b_hat
        gamma = gains.b1 + gains.b2 * norm_x1 + gains.b3 * norm_x2**2
        out = surf.psi * (safe_norm(surf.s) * norms[0] * gamma)
        return out, jnp.broadcast_to(gamma, surf.s.shape)

    law = _make_law(plant, robust, norm=norm, coriolis_velocity=coriolis_velocity,
                    structure=structure, grad_eps=grad_eps, surrogate_width=surrogate_width)

    def init(gains: NTSMCGains) -> ControllerState:
        n = plant.n
        b = jnp.stack([jnp.broadcast_to(gains.b1, (n,)), jnp.broadcast_to(gains.b2, (n,)),
                       jnp.broadcast_to(gains.b3, (n,))])
        return ControllerState(b)

    def step(gains: NTSMCGains, state: ControllerState, x, ref, model, dt):
        del dt
        u, surf, _, bound, e, de, _, _ = law(gains, state.b_hat, x, ref, model)
        return u, state, LawInfo(e, de, surf.s, bound)

    return Controller(init, step, "ntsmc", name)


def avntsmc(plant: Plant, *, norm: str = "2", coriolis_velocity: str = "measured",
            structure: str = "auto", grad_eps: float = 0.0, surrogate_width: float = 0.0,
            name: str = "AVNTSMC") -> Controller:
    """Adaptive vector NTSMC, Theorem 2: (30)-(35) with the boundary layer (47).

    ``Γ̂_i = b̂1_i + b̂2_i ||x1|| + b̂3_i ||x2||²``, ``w = κ Γ̂ ||s|| ||D|| ||J2|| + ...``, and
    the estimates follow (33)-(35), integrated by forward Euler over the sampling
    period: ``b̂_{k+1} = b̂_k + dt · b̂'(x_k, b̂_k)`` (docs/equations.md §5).

    Args: as :func:`ntsmc`.

    Returns:
        A :class:`Controller`; gains are :class:`AVNTSMCGains`.

    >>> from vntsmc_jax.plants import two_link_arm
    >>> avntsmc(two_link_arm()).kind
    'avntsmc'
    """

    def robust(gains: AVNTSMCGains, b_hat, surf, norms, norm_x1, norm_x2):
        gamma = b_hat[0] + b_hat[1] * norm_x1 + b_hat[2] * norm_x2**2
        out = surf.psi * gamma * (safe_norm(surf.s) * norms[1] * norms[2])
        return out, gamma

    law = _make_law(plant, robust, norm=norm, coriolis_velocity=coriolis_velocity,
                    structure=structure, grad_eps=grad_eps, surrogate_width=surrogate_width)

    def init(gains: AVNTSMCGains) -> ControllerState:
        return ControllerState(jnp.stack([gains.b1_0, gains.b2_0, gains.b3_0]))

    def step(gains: AVNTSMCGains, state: ControllerState, x, ref, model, dt):
        u, surf, norms, bound, e, de, norm_x1, norm_x2 = law(gains, state.b_hat, x, ref, model)
        common = surf.r * gains.lam * (safe_norm(surf.s) * norms[1] * norms[2])
        rate = jnp.stack([gains.d1 * common, gains.d2 * common * norm_x1,
                          gains.d3 * common * norm_x2**2])
        return u, ControllerState(state.b_hat + dt * rate), LawInfo(e, de, surf.s, bound)

    return Controller(init, step, "avntsmc", name)


def controller_for(gains, plant: Plant, **options) -> Controller:
    """The controller matching a gains pytree: :func:`avntsmc` for :class:`AVNTSMCGains`,
    :func:`ntsmc` for :class:`NTSMCGains`, with ``options`` passed on; for
    :class:`~vntsmc_jax._schedule.ScheduledGains`, the base gains' law on their schedule.

    >>> from vntsmc_jax import paper
    >>> from vntsmc_jax.plants import two_link_arm
    >>> controller_for(paper.GAINS["NTSMC1"], two_link_arm()).kind
    'ntsmc'
    """
    schedule = schedule_of(gains)
    if schedule is not None:  # the law of the base gains, on their schedule
        return scheduled(controller_for(base_gains(gains), plant, **options), schedule)
    return LAWS[law_of(gains)](plant, **options)


#: Law name (:func:`~vntsmc_jax._programs.law_of`) -> the controller factory.
LAWS = {"ntsmc": ntsmc, "avntsmc": avntsmc}
