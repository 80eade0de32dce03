"""Scaling an uncertainty model: every spread times one factor (sweeps, stress sets)."""

from __future__ import annotations

import math

from ._model import Uncertainty

__all__ = ["scale_uncertainty"]


def _scaled(values, factor: float):
    return None if values is None else tuple(factor * float(v) for v in values)


def scale_uncertainty(uncertainty: Uncertainty, factor: float) -> Uncertainty:
    """Every spread of ``uncertainty`` multiplied by ``factor`` (0: the nominal case).

    Scaled: parameter spreads, payload mass, initial-state spreads, disturbance amplitudes
    (sinusoid amplitude, noise standard deviation, step height) and measurement-noise
    standard deviations.  Frequencies, switch-on times and distributions are kept.  The
    sampler draws the same random numbers for every factor, so with one PRNG key the
    deviations of :func:`~vntsmc_jax.uncertainty.sample_realizations` from the nominal
    case scale exactly linearly (common random numbers: a sweep over factors is smooth).

    Args:
        uncertainty: the description to scale.
        factor: a finite number >= 0.  Parameter spreads must stay below 1 (uniform) or
            1/3 (normal); :func:`~vntsmc_jax.uncertainty.sample_realizations` checks.

    >>> from vntsmc_jax import get_scenario, default_uncertainty
    >>> from vntsmc_jax.uncertainty import scale_uncertainty
    >>> u = scale_uncertainty(default_uncertainty(get_scenario("arm")), 2.0)
    >>> u.payload.mass, u.x1_spread
    (0.4, (0.2, 0.2))
    """
    if not isinstance(uncertainty, Uncertainty):
        raise TypeError(f"expected an Uncertainty, got {type(uncertainty).__name__}")
    f = float(factor)
    if not (math.isfinite(f) and f >= 0.0):
        raise ValueError(f"factor must be a finite number >= 0, got {factor!r}")
    u = uncertainty
    return u._replace(
        true_params=tuple(p._replace(spread=f * p.spread) for p in u.true_params),
        model_params=tuple(p._replace(spread=f * p.spread) for p in u.model_params),
        payload=None if u.payload is None else u.payload._replace(mass=f * u.payload.mass),
        x1_spread=_scaled(u.x1_spread, f),
        x2_spread=_scaled(u.x2_spread, f),
        sinusoid=None if u.sinusoid is None
        else u.sinusoid._replace(amplitude=_scaled(u.sinusoid.amplitude, f)),
        noise=None if u.noise is None else u.noise._replace(std=_scaled(u.noise.std, f)),
        step=None if u.step is None else u.step._replace(height=_scaled(u.step.height, f)),
        x1_std=_scaled(u.x1_std, f),
        x2_std=_scaled(u.x2_std, f),
    )
