"""Reference trajectories ``x1d(t)`` with their first two derivatives."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["ReferenceSample", "from_position", "sinusoid"]

Array = jax.Array


class ReferenceSample(NamedTuple):
    """The desired trajectory at one instant."""

    x1d: Array  # (n,) desired x1
    dx1d: Array  # (n,) its time derivative
    ddx1d: Array  # (n,) its second time derivative


Reference = Callable[[Array], ReferenceSample]


def sinusoid(amplitude, frequency, phase=0.0, offset=0.0) -> Reference:
    """``x1d(t) = offset + amplitude sin(frequency t + phase)``, per DOF, analytic derivatives.

    Args:
        amplitude, frequency (rad/s), phase (rad), offset: (n,) arrays or scalars.

    The paper's reference (52) is ``sinusoid([1, 1], [π, π])``.

    >>> import jax.numpy as jnp
    >>> ref = sinusoid(jnp.ones(2), jnp.pi * jnp.ones(2))
    >>> ref(jnp.asarray(0.5)).x1d.tolist()
    [1.0, 1.0]
    """
    amplitude, frequency, phase, offset = map(jnp.asarray, (amplitude, frequency, phase, offset))

    def ref(t: Array) -> ReferenceSample:
        arg = frequency * t + phase
        s, c = jnp.sin(arg), jnp.cos(arg)
        return ReferenceSample(
            offset + amplitude * s,
            amplitude * frequency * c,
            -amplitude * frequency * frequency * s,
        )

    return ref


def from_position(position: Callable[[Array], Array]) -> Reference:
    """A reference from a smooth position function ``t -> (n,)``; derivatives by autodiff.

    >>> import jax.numpy as jnp
    >>> ref = from_position(lambda t: jnp.stack([t**2, t**3]))
    >>> ref(jnp.asarray(1.0)).ddx1d.tolist()
    [2.0, 6.0]
    """

    def velocity(t):
        return jax.jvp(position, (t,), (jnp.ones_like(t),))[1]

    def ref(t: Array) -> ReferenceSample:
        x, dx = jax.jvp(position, (t,), (jnp.ones_like(t),))
        _, ddx = jax.jvp(velocity, (t,), (jnp.ones_like(t),))
        return ReferenceSample(x, dx, ddx)

    return ref
