"""The ``"spacecraft"`` scenario: the rigid spacecraft of
:mod:`vntsmc_jax.plants.spacecraft` with its model error, reference, limits, presets and
default uncertainty model."""

from __future__ import annotations

from ..plants import spacecraft as _spacecraft
from ..plants.spacecraft import (
    HORIZON,
    SAMPLING_PERIOD,
    SATURATION,
    gains,
    initial_state,
    reference,
    rigid_spacecraft,
)
from ..uncertainty import Noise, ParamSpread, Sinusoid, Uncertainty
from .base import Scenario

__all__ = ["spacecraft_scenario"]


def _uncertainty():
    """Principal inertia ±10 % uniform (one factor per axis), products of inertia and the
    constant body torque ±50 %, attitude σ ±0.02 and rates ±0.01 rad/s uniform, a slow
    sinusoidal torque (amplitude ``U(0, [0.05, 0.02, 0.01])`` N·m, 0.01-0.1 Hz),
    band-limited noise torque (σ = [0.005, 0.002, 0.001] N·m, 1 Hz) and
    star-tracker/gyro-level measurement noise (σ 1e-5 on σ and on ω)."""
    return Uncertainty(
        true_params=(ParamSpread("inertia", 0.1, independent=True),
                     ParamSpread("products", 0.5, independent=True),
                     ParamSpread("bias_torque", 0.5, independent=True)),
        x1_spread=(0.02, 0.02, 0.02),
        x2_spread=(0.01, 0.01, 0.01),
        sinusoid=Sinusoid((0.05, 0.02, 0.01), (0.01, 0.1), 1),
        noise=Noise((0.005, 0.002, 0.001), 1.0, 8),
        x1_std=(1e-5, 1e-5, 1e-5),
        x2_std=(1e-5, 1e-5, 1e-5),
    )


def spacecraft_scenario():
    """The ``"spacecraft"`` :class:`~vntsmc_jax.scenarios.Scenario`.

    Plant :func:`rigid_spacecraft` with :data:`TRUE_PARAMS` (inertia 25, 10, 2.5 kg·m²,
    products of inertia, a constant disturbance torque) controlled with
    :data:`MODEL_PARAMS` (principal moments off by -15 %, +10 %, +20 %);
    reference :func:`reference`; initial state :func:`initial_state`; torque
    limits :data:`SATURATION`; ``Ts = 10 ms``; 30 s; gains :func:`gains`.

    >>> from vntsmc_jax.scenarios import get_scenario
    >>> sorted(get_scenario("spacecraft").gains)
    ['AVNTSMC', 'NTSMC']
    """
    return Scenario(
        name="spacecraft",
        plant=rigid_spacecraft(),
        true_params=_spacecraft.TRUE_PARAMS,
        model_params=_spacecraft.MODEL_PARAMS,
        x0=initial_state(),
        reference=reference,
        saturation=SATURATION,
        sampling_period=SAMPLING_PERIOD,
        horizon=HORIZON,
        gains=gains(),
        default_controller="AVNTSMC",
        description=(
            "rigid spacecraft attitude in MRP, inertia 25/10/2.5 kg·m² with ±20 % model error, "
            "±5/2/0.5 N·m, Ts = 10 ms"
        ),
        default_ntsmc="NTSMC",
        default_avntsmc="AVNTSMC",
        uncertainty=_uncertainty(),
        dof_names=("roll", "pitch", "yaw"),
        x1_unit="MRP",
        u_unit="N·m",
        # 0.1 MRP after the settle time (about 23 degrees about one axis): not tracking.
        lost_error=0.1,
    )
