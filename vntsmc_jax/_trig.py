"""Vectorizable float64 sine and cosine for the rollout's hot path.

XLA's CPU backend evaluates float64 ``sin``/``cos`` with scalar calls (about 16 ns each
on the reference machine, several times the cost of the rest of an arm dynamics
evaluation).  :func:`sincos` computes both with plain arithmetic that XLA fuses and
vectorizes: Cody–Waite reduction ``r = x - j π/2`` with a three-part ``π/2`` (exact for
``|x| < 2^19 π/2``, well past the rollout's divergence bound), then the fdlibm
minimax kernels on ``[-π/4, π/4]`` (errors below one ulp there) and a quadrant swap.
Results agree with ``jnp.sin``/``jnp.cos`` to about one ulp.  Derivatives are exact
(``d sin = cos dx``, ``d cos = -sin dx``).  float32 (and lower) inputs use ``jnp.sin``.

>>> import jax.numpy as jnp
>>> s, c = sincos(jnp.asarray([0.0, 1.0, 100.0]))
>>> bool(jnp.allclose(s, jnp.sin(jnp.asarray([0.0, 1.0, 100.0])), rtol=1e-15, atol=1e-16))
True
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["cos", "sin", "sincos"]

_2_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of π/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # next 33 bits
_PIO2_3T = 8.47842766036889956997e-32  # tail
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)


def _horner(z, coeffs):
    acc = coeffs[-1]
    for c in coeffs[-2::-1]:
        acc = c + z * acc
    return acc


def _sincos64(x):
    j = jnp.round(x * _2_OVER_PI)
    r = ((x - j * _PIO2_1) - j * _PIO2_2) - j * _PIO2_3
    r = r - j * _PIO2_3T
    z = r * r
    s = r + (r * z) * _horner(z, _S)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * z) * _horner(z, _C))
    quadrant = jnp.bitwise_and(j.astype(jnp.int64), 3)
    swap = jnp.bitwise_and(quadrant, 1) == 1
    sin_x = jnp.where(swap, c, s)
    cos_x = jnp.where(swap, s, c)
    sin_x = jnp.where(quadrant >= 2, -sin_x, sin_x)
    cos_x = jnp.where((quadrant == 1) | (quadrant == 2), -cos_x, cos_x)
    finite = jnp.isfinite(x)
    nan = jnp.full_like(x, jnp.nan)
    return jnp.where(finite, sin_x, nan), jnp.where(finite, cos_x, nan)


@jax.custom_jvp
def sincos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)`` elementwise, vectorized for float64 (see module docs)."""
    x = jnp.asarray(x)
    if x.dtype != jnp.float64:
        return jnp.sin(x), jnp.cos(x)
    return _sincos64(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


def sin(x: jax.Array) -> jax.Array:
    """``sin x`` (see :func:`sincos`)."""
    return sincos(x)[0]


def cos(x: jax.Array) -> jax.Array:
    """``cos x`` (see :func:`sincos`)."""
    return sincos(x)[1]
