"""External disturbances entering the plant's input channel: ``x2' = f2 + G (u + d(t))``.

A disturbance is a pure function ``d(params, t) -> (n,)`` whose ``params`` are an
argument of the rollout, so a batch of disturbances is a batch of params.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["sampled", "sinusoidal"]

Array = jax.Array


def sampled(period: float):
    """A disturbance sampled as ``signal (K, n)`` at ``t = j · period``, linearly interpolated.

    The returned function takes the signal as its params; it is held at its
    last value past the end.

    >>> import jax.numpy as jnp
    >>> d = sampled(0.5)
    >>> d(jnp.asarray([[0.0], [1.0]]), jnp.asarray(0.25)).tolist()
    [0.5]
    """

    def d(signal: Array, t: Array) -> Array:
        pos = jnp.clip(t / period, 0.0, signal.shape[0] - 1.0)
        j = jnp.clip(jnp.floor(pos).astype(jnp.int32), 0, signal.shape[0] - 2)
        frac = pos - j
        return signal[j] * (1.0 - frac) + signal[j + 1] * frac

    return d


def sinusoidal(params, t: Array) -> Array:
    """``d_i(t) = a_i sin(ω_i t + φ_i)``; ``params = (a, ω, φ)``, each (n,)."""
    a, w, phi = params
    return a * jnp.sin(w * t + phi)
