"""The paper's 2-DOF manipulator, equation (48) (docs/equations.md §6).

    M(q) q'' + C(q, q') q' + D q' + g(q) = τ

    M = [[k1 + 2 k2 cos q2,  k3 + k2 cos q2],
         [k3 + k2 cos q2,    k3           ]]
    g = [k4 sin q1 + k5 sin(q1 + q2),  k5 sin(q1 + q2)]

Sines and cosines use the vectorized :mod:`vntsmc_jax._trig` (equal to ``jnp.sin`` to
about one ulp, several times faster in batched float64 rollouts).

Two Coriolis matrices are offered.  ``"paper"`` (the default) is (48) as
printed, ``C = [[-h q2', -h q2'], [h q1', 0]]`` with ``h = k2 sin q2``; its
``C q'`` lacks one ``-h q1' q2'`` term, so ``M' - 2C`` is not skew-symmetric
and the unforced arm does not conserve energy.  ``"christoffel"`` is
``C = [[-h q2', -h (q1' + q2')], [h q1', 0]]``, the physically consistent form.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._lazy import LazyConstants
from .._plant import Mechanical, Plant
from .._trig import cos as _cos
from .._trig import sin as _sin
from .._trig import sincos as _sincos

__all__ = ["ArmParams", "PAPER_MODEL_PARAMS", "PAPER_TRUE_PARAMS", "arm_energy", "two_link_arm"]

Array = jax.Array

CORIOLIS_FORMS = ("paper", "christoffel")


#: The default of :attr:`ArmParams.damping`: a read-only NumPy array, so that defining the
#: class builds no JAX array (importing the library starts no JAX backend).
_NO_DAMPING = np.zeros(2)
_NO_DAMPING.flags.writeable = False


class ArmParams(NamedTuple):
    """Lumped parameters of the arm (SI units), each a scalar.

    ``damping`` is the viscous damping ``D = diag(damping)`` (2,), zero in the paper
    (default: zeros).
    """

    k1: Array
    k2: Array
    k3: Array
    k4: Array
    k5: Array
    damping: Array = _NO_DAMPING


def _params(k1, k2, k3, k4, k5) -> ArmParams:
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    return ArmParams(f(k1), f(k2), f(k3), f(k4), f(k5), jnp.zeros(2))


# Declared only: built on first use by ``__getattr__`` (importing builds no array).
#: The simulated arm of the paper (section 4).
PAPER_TRUE_PARAMS: ArmParams
#: What the controller believes: k4 = 97 instead of 74.48 (section 4).
PAPER_MODEL_PARAMS: ArmParams

#: ``k1 .. k5`` of :data:`PAPER_TRUE_PARAMS` and :data:`PAPER_MODEL_PARAMS`.
_PAPER_K = {
    "PAPER_TRUE_PARAMS": (8.77, 0.51, 0.76, 74.48, 6.174),
    "PAPER_MODEL_PARAMS": (8.77, 0.51, 0.76, 97.0, 6.174),
}


_CONSTANTS = LazyConstants(__name__, {name: (lambda k=k: _params(*k))
                                      for name, k in _PAPER_K.items()})


def _paper_params(name: str = "PAPER_TRUE_PARAMS") -> ArmParams:
    """``PAPER_TRUE_PARAMS`` or ``PAPER_MODEL_PARAMS``, built on first use in the current
    precision (float64 while ``jax_enable_x64`` is on) and cached per precision."""
    return _CONSTANTS.get(name)


# PEP 562: the paper's params are built on first use, so that importing builds no array.
__getattr__ = _CONSTANTS.getattr


def __dir__():
    return _CONSTANTS.dir(globals())


def mass_matrix(params: ArmParams, q: Array) -> Array:
    """``M(q)`` (2, 2), symmetric positive definite for the paper's k."""
    c2 = _cos(q[1])
    m11 = params.k1 + 2.0 * params.k2 * c2
    m12 = params.k3 + params.k2 * c2
    return jnp.stack([jnp.stack([m11, m12]), jnp.stack([m12, params.k3 + 0.0 * c2])])


def gravity(params: ArmParams, q: Array) -> Array:
    """``g(q)`` (2,)."""
    s12 = _sin(q[0] + q[1])
    return jnp.stack([params.k4 * _sin(q[0]) + params.k5 * s12, params.k5 * s12])


def _coriolis_fn(form: str):
    if form not in CORIOLIS_FORMS:
        raise ValueError(f"coriolis must be one of {CORIOLIS_FORMS}, got {form!r}")

    def coriolis(params: ArmParams, q: Array, dq: Array) -> Array:
        h = params.k2 * _sin(q[1])
        c12 = -h * dq[1] if form == "paper" else -h * (dq[0] + dq[1])
        return jnp.stack([jnp.stack([-h * dq[1], c12]), jnp.stack([h * dq[0], 0.0 * h])])

    return coriolis


def _terms_fn(form: str):
    """``terms(params, q, dq, v) -> (M, C v + D v + g)`` in one function.

    The same arithmetic as :func:`mass_matrix`, :func:`gravity`, the Coriolis matrix and
    :func:`damping` (checked against them in the tests), written on scalars with three
    trigonometric values from one vectorized :func:`~vntsmc_jax._trig.sincos` call (the
    same values as three calls, a third of the kernel's operations) instead of four calls
    and no matrix for ``C`` or ``D``: a smaller scan body, which traces, compiles and
    differentiates faster.  (A fused
    ``q''`` with the 2×2 solve inlined ran the forward pass slower on CPU, XLA fusing it
    worse; the plant keeps :func:`solve2` on ``M``.)
    """

    def scalars(params: ArmParams, q: Array, dq: Array, v: Array):
        q1, q2 = q[0], q[1]
        # one vectorized kernel call for the three angles (the same values as three calls)
        sn, cs = _sincos(jnp.stack([q1, q2, q1 + q2]))
        s1, s2, c2, s12 = sn[0], sn[1], cs[1], sn[2]
        k1, k2, k3, k4, k5 = params.k1, params.k2, params.k3, params.k4, params.k5
        m11, m12, m22 = k1 + 2.0 * k2 * c2, k3 + k2 * c2, k3 + 0.0 * c2
        dq1, dq2, v1, v2 = dq[0], dq[1], v[0], v[1]
        h = k2 * s2
        c12 = -h * dq2 if form == "paper" else -h * (dq1 + dq2)
        dv = params.damping * v
        b1 = ((-h * dq2) * v1 + c12 * v2 + dv[0]) + (k4 * s1 + k5 * s12)
        b2 = ((h * dq1) * v1 + dv[1]) + k5 * s12
        return m11, m12, m22, b1, b2

    def terms(params: ArmParams, q: Array, dq: Array, v: Array):
        m11, m12, m22, b1, b2 = scalars(params, q, dq, v)
        M = jnp.stack([jnp.stack([m11, m12]), jnp.stack([m12, m22])])
        return M, jnp.stack([b1, b2])

    return terms


def damping(params: ArmParams) -> Array:
    """``D`` (2, 2)."""
    return jnp.diag(params.damping)


def solve2(M: Array, b: Array) -> Array:
    """Solve ``M x = b`` for a 2×2 ``M`` by Cramer's rule (exact closed form)."""
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    x0 = (M[1, 1] * b[0] - M[0, 1] * b[1]) / det
    x1 = (M[0, 0] * b[1] - M[1, 0] * b[0]) / det
    return jnp.stack([x0, x1])


def two_link_arm(coriolis: str = "paper") -> Plant:
    """The paper's 2-DOF manipulator (48) as an n-order :class:`Plant`.

    ``x1 = q``, ``x2 = q'``, ``f1 = x2`` (so ``J1 = 0``, ``J2 = I``),
    ``f2 = -M⁻¹(C q' + D q' + g)``, ``G = M⁻¹``.

    Args:
        coriolis: ``"paper"`` (the matrix printed in (48), default) or
            ``"christoffel"`` (energy-consistent form), used by the true plant and
            the controller's model alike.

    Returns:
        A :class:`Plant` with a :class:`Mechanical` structure; params are :class:`ArmParams`.

    >>> arm = two_link_arm()
    >>> arm.n
    2
    """
    cor = _coriolis_fn(coriolis)
    mech = Mechanical(mass=mass_matrix, coriolis=cor, gravity=gravity, damping=damping,
                      solve=solve2, terms=_terms_fn(coriolis))

    def f1(params, x1, x2):
        del params, x1
        return x2

    def f2(params, x1, x2):
        M = mass_matrix(params, x1)
        return -jnp.linalg.solve(M, mech.bias(params, x1, x2, x2))

    def G(params, x1, x2):
        del x2
        return jnp.linalg.inv(mass_matrix(params, x1))

    def jacobian_fn(params, x1, x2):
        del params, x2
        eye = jnp.eye(2, dtype=x1.dtype)
        return jnp.zeros_like(eye), eye

    return Plant(
        n=2,
        f1=f1,
        f2=f2,
        G=G,
        name=f"two_link_arm[{coriolis}]",
        mechanical=mech,
        jacobian_fn=jacobian_fn,
    )


def arm_energy(params: ArmParams, q: Array, dq: Array) -> Array:
    """Total energy ``½ q'ᵀ M q' - k4 cos q1 - k5 cos(q1 + q2)`` (docs/equations.md §8)."""
    M = mass_matrix(params, q)
    return 0.5 * dq @ M @ dq - params.k4 * jnp.cos(q[0]) - params.k5 * jnp.cos(q[0] + q[1])


#: Gravity used by the payload model [m/s²].
GRAVITY = 9.81


def payload_params(params, mass: Array, l1: float, l2: float, g: float = GRAVITY):
    """Arm params with a point payload ``mass`` at the tip of link 2, by (P1).

        Δk1 = m (l1² + l2²),  Δk2 = m l1 l2,  Δk3 = m l2²,  Δk4 = m g l1,  Δk5 = m g l2

    >>> from vntsmc_jax.plants import PAPER_TRUE_PARAMS
    >>> float(payload_params(PAPER_TRUE_PARAMS, 1.0, 1.0, 2.0).k3)
    4.76
    """
    return params._replace(
        k1=params.k1 + mass * (l1 * l1 + l2 * l2),
        k2=params.k2 + mass * l1 * l2,
        k3=params.k3 + mass * l2 * l2,
        k4=params.k4 + mass * g * l1,
        k5=params.k5 + mass * g * l2,
    )


def payload_lengths(spec, nominal) -> tuple[float, float]:
    """Link lengths of (P1): ``spec.l1``/``spec.l2``, or ``k2 g / k5`` and ``3 k3 g / (2 k5)``
    of the nominal true params (link 2 as a uniform rod)."""
    import numpy as np

    k2, k3, k5 = (float(np.asarray(getattr(nominal, f))) for f in ("k2", "k3", "k5"))
    l1 = spec.l1 if spec.l1 is not None else k2 * spec.g / k5
    l2 = spec.l2 if spec.l2 is not None else 3.0 * k3 * spec.g / (2.0 * k5)
    return float(l1), float(l2)


def arm_payload(params, mass: Array, spec, nominal=None):
    """The arm scenario's payload physics: ``params`` with a point ``mass`` at the tip of
    link 2 (:func:`payload_params`, lengths :func:`payload_lengths` of ``nominal``, default
    ``PAPER_TRUE_PARAMS``)."""
    l1, l2 = payload_lengths(spec, _paper_params() if nominal is None else nominal)
    return payload_params(params, mass, l1, l2, spec.g)
