"""Rigid-spacecraft attitude in modified Rodrigues parameters: an n-order plant with ``f1 ≠ x2``.

    x1 = σ  (3,) modified Rodrigues parameters (MRP) of the body frame
    x2 = ω  (3,) body angular velocity, rad/s

    σ' = f1(σ, ω) = B(σ) ω,   B(σ) = ¼ [(1 - σᵀσ) I + 2 [σ×] + 2 σ σᵀ]
    ω' = J⁻¹ (-ω × J ω + τ_b) + J⁻¹ (u + d)

so ``f2 = J⁻¹(-ω × Jω + τ_b)`` and ``G = J⁻¹``.  Unlike a manipulator,
``J1 = ∂f1/∂σ ≠ 0`` and ``J2 = ∂f1/∂ω = B(σ)`` is full and state dependent, so
every term of laws (12) and (30) is exercised.

``σ = tan(θ/4) ê`` for a rotation by ``θ`` about the unit axis ``ê``: the
parameters are singular only at ``θ = ±360°``.  No switching to the shadow set
is done (it would make the tracking error jump), so keep attitudes and
references within ``|σ| < 1`` (rotations below 180°), which a tracking
controller does.  ``BᵀB = ((1 + σᵀσ)/4)² I``, so ``J2 G_0 = B(σ) J_0⁻¹`` is
never singular.

>>> import jax.numpy as jnp
>>> from vntsmc_jax.plants.spacecraft import TRUE_PARAMS
>>> plant = rigid_spacecraft()
>>> plant.f1(TRUE_PARAMS, jnp.zeros(3), jnp.asarray([4.0, 0.0, 0.0])).tolist()
[1.0, 0.0, 0.0]
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._lazy import LazyConstants
from .._plant import Plant

__all__ = [
    "HORIZON",
    "INITIAL_ERROR",
    "MODEL_PARAMS",
    "SAMPLING_PERIOD",
    "SATURATION",
    "SpacecraftParams",
    "TRUE_PARAMS",
    "gains",
    "inertia_matrix",
    "initial_state",
    "mrp_jacobians",
    "mrp_kinematics",
    "reference",
    "skew",
    "rigid_spacecraft",
    "spacecraft_params",
]

Array = jax.Array


class SpacecraftParams(NamedTuple):
    """Mass properties and a constant body torque (SI units)."""

    inertia: Array  # (3,) principal moments J_11, J_22, J_33, kg·m²
    products: Array  # (3,) off-diagonal entries (J_12, J_13, J_23) of the inertia matrix
    bias_torque: Array  # (3,) constant external body torque τ_b (e.g. solar pressure), N·m


def spacecraft_params(inertia, products=(0.0, 0.0, 0.0), bias_torque=(0.0, 0.0, 0.0)):
    """Build :class:`SpacecraftParams`; the inertia matrix must be symmetric positive definite.

    Args:
        inertia: (3,) diagonal of the inertia matrix, kg·m².
        products: (3,) off-diagonal entries ``(J_12, J_13, J_23)``.
        bias_torque: (3,) constant external torque, N·m.

    Raises:
        ValueError: on a wrong shape, a non-finite value or an inertia that is not
            positive definite.

    >>> p = spacecraft_params([25.0, 10.0, 2.5])
    >>> p.inertia.tolist()
    [25.0, 10.0, 2.5]
    """
    arrs = []
    for name, v in (("inertia", inertia), ("products", products), ("bias_torque", bias_torque)):
        a = np.asarray(v, dtype=float)
        if a.shape != (3,):
            raise ValueError(f"spacecraft {name} must have shape (3,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"spacecraft {name} is not finite: {a.tolist()}")
        arrs.append(a)
    params = SpacecraftParams(*(jnp.asarray(a) for a in arrs))
    eig = np.linalg.eigvalsh(np.asarray(inertia_matrix(params)))
    if not np.all(eig > 0):
        raise ValueError(
            f"spacecraft inertia matrix is not positive definite (eigenvalues {eig.tolist()})"
        )
    return params


def skew(v: Array) -> Array:
    """The cross-product matrix ``[v×]`` (3, 3): ``[v×] w = v × w``."""
    z = jnp.zeros_like(v[0])
    return jnp.stack([
        jnp.stack([z, -v[2], v[1]]),
        jnp.stack([v[2], z, -v[0]]),
        jnp.stack([-v[1], v[0], z]),
    ])


def inertia_matrix(params: SpacecraftParams) -> Array:
    """The symmetric inertia matrix ``J`` (3, 3) from principal moments and products."""
    j1, j2, j3 = params.inertia[0], params.inertia[1], params.inertia[2]
    p12, p13, p23 = params.products[0], params.products[1], params.products[2]
    return jnp.stack([
        jnp.stack([j1, p12, p13]),
        jnp.stack([p12, j2, p23]),
        jnp.stack([p13, p23, j3]),
    ])


def _inv3(A: Array) -> Array:
    """Inverse of a 3×3 matrix by cofactors (exact closed form; no LAPACK call)."""
    r0, r1, r2 = A[0], A[1], A[2]
    cols = jnp.stack([jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)], axis=1)
    return cols / jnp.dot(r0, jnp.cross(r1, r2))


def mrp_kinematics(sigma: Array) -> Array:
    """``B(σ) = ¼ [(1 - σᵀσ) I + 2 [σ×] + 2 σ σᵀ]`` (3, 3), so that ``σ' = B(σ) ω``.

    >>> import jax.numpy as jnp
    >>> mrp_kinematics(jnp.zeros(3)).diagonal().tolist()
    [0.25, 0.25, 0.25]
    """
    eye = jnp.eye(3, dtype=sigma.dtype)
    return 0.25 * ((1.0 - sigma @ sigma) * eye + 2.0 * skew(sigma) + 2.0 * jnp.outer(sigma, sigma))


def mrp_jacobians(params: SpacecraftParams, sigma: Array, omega: Array) -> tuple[Array, Array]:
    """Closed-form ``(J1, J2) = (∂(B(σ)ω)/∂σ, B(σ))``, each (3, 3).

    ``J1 = ¼ [-2 ω σᵀ - 2 [ω×] + 2 (σᵀω) I + 2 σ ωᵀ]``.
    """
    del params
    eye = jnp.eye(3, dtype=sigma.dtype)
    J1 = 0.5 * (-jnp.outer(omega, sigma) - skew(omega) + (sigma @ omega) * eye
                + jnp.outer(sigma, omega))
    return J1, mrp_kinematics(sigma)


def rigid_spacecraft() -> Plant:
    """The rigid spacecraft in MRP as an n-order :class:`Plant` (n = 3).

    ``f1 = B(σ) ω``, ``f2 = J⁻¹(-ω × Jω + τ_b)``, ``G = J⁻¹``; params are
    :class:`SpacecraftParams`.  ``jacobian_fn`` is the closed form
    :func:`mrp_jacobians`; ``structure="general"`` controllers use autodiff instead.

    >>> rigid_spacecraft().n
    3
    """

    def f1(params, x1, x2):
        del params
        return mrp_kinematics(x1) @ x2

    def f2(params, x1, x2):
        del x1
        J = inertia_matrix(params)
        return _inv3(J) @ (-jnp.cross(x2, J @ x2) + params.bias_torque)

    def G(params, x1, x2):
        del x1, x2
        return _inv3(inertia_matrix(params))

    return Plant(n=3, f1=f1, f2=f2, G=G, name="spacecraft_mrp", jacobian_fn=mrp_jacobians)


# Declared only: built on first use by ``__getattr__`` (importing builds no array).
#: The simulated spacecraft: principal moments differ tenfold between axes, small
#: products of inertia and a constant disturbance torque the model does not know.
TRUE_PARAMS: SpacecraftParams
#: What the controller believes: principal moments off by -15 %, +10 %, +20 %; no
#: products of inertia, no disturbance torque.
MODEL_PARAMS: SpacecraftParams

#: The arguments of :func:`spacecraft_params` for :data:`TRUE_PARAMS` and :data:`MODEL_PARAMS`.
_PARAMS = {
    "TRUE_PARAMS": dict(inertia=(25.0, 10.0, 2.5), products=(0.4, -0.2, 0.1),
                        bias_torque=(0.02, -0.01, 0.01)),
    "MODEL_PARAMS": dict(inertia=(21.25, 11.0, 3.0)),
}


_CONSTANTS = LazyConstants(__name__, {name: (lambda kw=kw: spacecraft_params(**kw))
                                      for name, kw in _PARAMS.items()})


def _params(name: str) -> SpacecraftParams:
    """``TRUE_PARAMS`` or ``MODEL_PARAMS``, built on first use in the current precision
    (float64 while ``jax_enable_x64`` is on) and cached per precision."""
    return _CONSTANTS.get(name)


# PEP 562: TRUE_PARAMS and MODEL_PARAMS are built on first use.
__getattr__ = _CONSTANTS.getattr


def __dir__():
    return _CONSTANTS.dir(globals())

#: Sampling period of the attitude controller (s): 100 Hz.
SAMPLING_PERIOD = 0.01
#: Actuator torque limits per body axis (N·m), ±.
SATURATION = (5.0, 2.0, 0.5)
#: Default simulated time (s).
HORIZON = 30.0
#: Reference σ_d(t) = A sin(w t + φ) per axis (peak rotations ≈ 46°, 34°, 57°).
REFERENCE_AMPLITUDE = (0.2, 0.15, 0.25)
REFERENCE_FREQUENCY = (0.2, 0.25, 0.3)  # rad/s
REFERENCE_PHASE = (0.0, 1.0, 2.0)  # rad
#: Initial attitude error σ(0) - σ_d(0) (≈ 23°, 18°, 14°); the spacecraft starts at rest.
INITIAL_ERROR = (0.1, -0.08, 0.06)


def reference(t):
    """The default smooth attitude reference ``σ_d(t) = A sin(w t + φ)`` per axis."""
    from .._reference import sinusoid

    return sinusoid(jnp.asarray(REFERENCE_AMPLITUDE), jnp.asarray(REFERENCE_FREQUENCY),
                    jnp.asarray(REFERENCE_PHASE))(t)


def gains():
    """The scenario's named gains ``{"NTSMC": ..., "AVNTSMC": ...}``.

    Both use ``p/q = 7/5``, ``λ = 10``, ``ς = 10⁻³`` on every axis.  The paper's
    ``9/5`` makes the equivalent term ``sig(ε', 2 - p/q) = sig(ε', 0.2)`` so stiff
    near ``ε' = 0`` that a 10 ms zero-order hold chatters over the whole torque
    range; ``7/5`` (``sig(ε', 0.6)``) is smooth at 100 Hz.  ``λ = 10`` slows the
    sliding phase (26) to the ≈ 10 s a 0.5 N·m axis can follow.  NTSMC's scalar
    bound ``Γ = 1 + 2 ||σ|| + 20 ||ω||²`` covers the model error on the heavy
    axes.  AVNTSMC (30)-(35) starts lower on the heavy axes and higher on the
    light third axis, where the relative inertia error, the products of inertia
    and the disturbance torque are largest, and adapts three times faster there.
    """
    from .._gains import avntsmc_gains, ntsmc_gains

    common = dict(p=7, q=5, lam=10.0, varsigma=1e-3, n=3)
    return {
        "NTSMC": ntsmc_gains(b1=1.0, b2=2.0, b3=20.0, **common),
        "AVNTSMC": avntsmc_gains(
            d1=[5.0, 5.0, 20.0], d2=[5.0, 5.0, 20.0], d3=[10.0, 10.0, 10.0],
            b1_0=[0.5, 0.5, 1.0], b2_0=[1.0, 1.0, 1.0], b3_0=[0.0, 0.0, 0.0], **common,
        ),
    }


def initial_state():
    """``(σ(0), ω(0))``: :data:`INITIAL_ERROR` off the reference, at rest."""
    from .._plant import PlantState

    sigma0 = reference(jnp.asarray(0.0)).x1d + jnp.asarray(INITIAL_ERROR)
    return PlantState(sigma0, jnp.zeros(3))
