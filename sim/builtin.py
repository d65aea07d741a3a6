"""The built-in controllers' parameters and factories (the registry's ``eimc``, ``piv``, ``imc``, ``lqr``, ``mpc``).

Each factory takes its validated parameters and the :class:`sim.design.DesignPlant` and
designs on the twin's own linearisation, as any user's controller would.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, Field

from maglev.controllers.base import DESIGN_GAP_M
from maglev.controllers.eimc import EIMC, PAPER_K2_THETA_S, PAPER_THETA_S, design_eimc, model_from_linearization
from maglev.controllers.imc import ConventionalIMC
from maglev.controllers.lqr import LQR, VoltageRail, design_lqr
from maglev.controllers.mpc import MPC, design_mpc
from maglev.controllers.piv import PIV, design_piv
from maglev.sim.design import DesignPlant
from maglev.sim.fields import SETTINGS_CONFIG, DelayMS, GapMM, Positive
from maglev.sim.registry import PARAMS_ATTRIBUTE
from maglev.twin.sensor import SensorParams


class _DesignGap(BaseModel):
    model_config = SETTINGS_CONFIG

    design_gap_mm: GapMM = Field(
        DESIGN_GAP_M * 1e3, description="the gap the design linearises at [mm] (eq. 32 and Quanser: 6 mm)"
    )


class _AtSetpoint(BaseModel):
    model_config = SETTINGS_CONFIG

    design_gap_mm: GapMM | None = Field(
        None, description="the gap the chain model is linearised at [mm]; none: the run's set-point (setpoint_mm)"
    )

    def design_gap_m(self, plant: DesignPlant) -> float:
        """The gap the design linearises at [m]: the one given, or the run's set-point."""
        return plant.setpoint_m if self.design_gap_mm is None else self.design_gap_mm * 1e-3


class IMCParams(_DesignGap):
    """The conventional IMC's parameters (paper section 3)."""

    lambda_s: float = Field(
        0.2,
        ge=1e-4,
        le=10.0,
        description="the IMC filter's λ [s] (eq. 9), 0.1 ms to 10 s (below a tenth of the fastest "
        "control period the discrete filter passes everything and its design is round-off)",
    )
    theta_ms: DelayMS = Field(PAPER_THETA_S * 1e3, description="the model delay θ [ms] (eq. 32: 1 ms)")
    update_model_delay: bool = Field(True, description="the model delay becomes θ + the run's added delay")

    def model_delay_ms(self, added_delay_ms: float) -> float:
        """θ, plus the run's added command delay when ``update_model_delay`` [ms]."""
        return self.theta_ms + (added_delay_ms if self.update_model_delay else 0.0)


class EIMCParams(IMCParams):
    """The EIMC's parameters (paper section 4, eqs. 19–26)."""

    k2_theta_ms: Positive = Field(
        PAPER_K2_THETA_S * 1e3,
        description="the θ at which K2's rule, eqs. (24)–(25), is evaluated [ms] (eq. 35: 10 ms)",
    )
    k2_kc_A_per_m: float | None = Field(
        None, lt=0, ge=-1e5, description="K2's K_c [A/m] given directly (< 0, like K); none: eq. (24)"
    )
    k2_tau_s: Positive | None = Field(None, le=10.0, description="K2's τ_c [s] given directly; none: eq. (25)")


class PIVParams(_DesignGap):
    """Quanser's PIV design specification (``docs/plant.md``)."""

    overshoot: float = Field(0.05, gt=0, lt=1, description="the designed step overshoot, a fraction (5 %)")
    settling_time_s: Positive = Field(0.3, le=10.0, description="the designed 2 % settling time [s]")
    p0_rad_s: Positive = Field(30.0, le=1e4, description="the third closed-loop pole [rad/s]")
    integrator_limit_A: Positive = Field(1.0, le=3.0, description="the integral term's clamp [A]")


class LQRParams(_AtSetpoint):
    """The LQR's weights (Bryson's rule: the largest value each quantity should take) and its
    Kalman filter's noise model (``controllers/lqr.py``)."""

    gap_error_mm: Positive = Field(1.0, le=14.0, description="the gap error weighted as one unit of cost [mm]")
    integral_error_mm_s: Positive = Field(0.3, le=100.0, description="the integrated error weighted as one unit [mm·s]")
    current_A: Positive = Field(0.3, le=3.0, description="the command deviation weighted as one unit [A]")
    process_noise_A: Positive = Field(0.1, le=10.0, description="σ of the Kalman filter's input disturbance [A]")
    measurement_noise_mm: Positive | None = Field(
        None, le=1.0, description="σ of the measurement noise [mm]; none: the sensor's noise and the ADC's quantisation"
    )
    include_command_delay: bool = Field(True, description="the chain model includes the run's added command delay")
    voltage_anti_windup: bool = Field(
        True, description="the integral holds while the predicted voltage is beyond the ±24 V rail"
    )
    rail_aware_filter: bool = Field(
        False,
        description="with voltage_anti_windup: the filter predicts with the voltage the rail lets through, "
        "within rail_filter_band_mm of the design gap (the step test's down edge: 5.5 % overshoot against 67 %; "
        "the regulatory test's peak: 0.87 mm against 0.63 mm)",
    )
    rail_filter_band_mm: Positive = Field(
        2.0,
        le=14.0,
        description="the rail-aware filter predicts with the clipped voltage only within this of the design gap [mm]",
    )


class MPCParams(_AtSetpoint):
    """The MPC's weights (Bryson's rule), horizon and estimator noise model (``controllers/mpc.py``)."""

    gap_error_mm: Positive = Field(0.5, le=14.0, description="the gap error weighted as one unit of cost [mm]")
    current_A: Positive = Field(0.3, le=3.0, description="the command deviation weighted as one unit [A]")
    horizon_blocks: int = Field(30, ge=1, le=200, description="the horizon's number of blocks")
    block_samples: int = Field(4, ge=1, le=50, description="control periods a block holds the command for")
    process_noise_A: Positive = Field(0.02, le=10.0, description="σ of the Kalman filter's input noise [A]")
    disturbance_noise_A: Positive = Field(
        0.0005, le=1.0, description="σ of the force disturbance's step each period, as coil current [A] (offset-free)"
    )
    measurement_noise_mm: Positive | None = Field(
        None, le=1.0, description="σ of the gap's measurement noise [mm]; none: the sensor's noise and the ADC's"
    )
    include_command_delay: bool = Field(True, description="the chain model includes the run's added command delay")


def eimc(params: EIMCParams, plant: DesignPlant) -> EIMC:
    """The EIMC of Fig. 3, its model (K, τ₁, τ₂) from the twin's linearisation at the design gap."""
    gap = params.design_gap_mm * 1e-3
    model = model_from_linearization(plant.linearization(gap))
    design = design_eimc(
        **model,
        theta_s=params.model_delay_ms(plant.command_delay_s * 1e3) * 1e-3,
        k2_theta_s=params.k2_theta_ms * 1e-3,
        lambda_s=params.lambda_s,
        k2_gain=params.k2_kc_A_per_m,
        k2_tau_s=params.k2_tau_s,
    )
    return EIMC(design, plant.dt, gap, plant.equilibrium_current_A(gap))


def piv(params: PIVParams, plant: DesignPlant) -> PIV:
    """Quanser's pole-placement PIV + feed-forward at the design gap."""
    design = design_piv(
        plant.params,
        params.design_gap_mm * 1e-3,
        overshoot=params.overshoot,
        settling_time_s=params.settling_time_s,
        p0_rad_s=params.p0_rad_s,
        integrator_limit_A=params.integrator_limit_A,
    )
    return PIV(design, plant.dt)


def imc(params: IMCParams, plant: DesignPlant) -> ConventionalIMC:
    """The conventional IMC of Fig. 1 on the twin's linearisation at the design gap."""
    gap = params.design_gap_mm * 1e-3
    model = model_from_linearization(plant.linearization(gap))
    return ConventionalIMC(
        **model,
        theta_s=params.model_delay_ms(plant.command_delay_s * 1e3) * 1e-3,
        lambda_s=params.lambda_s,
        dt=plant.dt,
        operating_gap_m=gap,
        operating_current_A=plant.equilibrium_current_A(gap),
    )


def lqr(params: LQRParams, plant: DesignPlant) -> LQR:
    """LQR + integral + Kalman filter on the chain model at the design gap (``maglev linearize --chain``)."""
    gap = params.design_gap_m(plant)
    chain = plant.chain(gap, include_delay=params.include_command_delay)
    noise_m = _gap_noise_m(params.measurement_noise_mm)
    design = design_lqr(
        chain.A,
        chain.B,
        chain.C,
        plant.dt,
        gap_error_m=params.gap_error_mm * 1e-3,
        integral_error_m_s=params.integral_error_mm_s * 1e-3,
        current_A=params.current_A,
        process_noise_A=params.process_noise_A,
        measurement_noise_m=noise_m,
        state_labels=chain.state_labels,
    )
    rail = None
    if params.voltage_anti_windup:
        from maglev.sim.linear import chain_voltage_input  # python-control: imported when designed

        both = plant.chain(gap, include_delay=params.include_command_delay, outputs=("gap_m", "voltage_V"))
        lin, limits = plant.linearization(gap), plant.chain_limits(gap)
        delay = plant.command_delay_samples if params.include_command_delay else 0
        rail = VoltageRail(
            C_V=np.asarray(both.C, dtype=float)[1],
            D_V=float(np.asarray(both.D)[1, 0]),
            G=chain_voltage_input(lin.A, lin.B, plant.dt, delay),
            limits_V=limits.voltage_deviation_V,
            filter_clips=params.rail_aware_filter,
            clip_band_m=params.rail_filter_band_mm * 1e-3,
        )
    return LQR(design, gap, plant.equilibrium_current_A(gap), rail=rail, post_gap_m=_post_reading_m(plant))


def _gap_noise_m(noise_mm: float | None) -> float:
    """σ of the gap measurement [m]: given, or the sensor's noise and the ADC's quantisation q/√12."""
    sensor = SensorParams()
    return noise_mm * 1e-3 if noise_mm is not None else math.hypot(sensor.noise_std_m, sensor.count_m / math.sqrt(12))


def _post_reading_m(plant: DesignPlant) -> float:
    """A reading at or beyond this gap is the ball on the post: within 0.05 mm of it, ADC noise included [m]."""
    return plant.params.on_post_gap_m - 5e-5


#: each chain state's typical size, by its unit (``sim.linear.CHAIN_STATES``), for the MPC's solver
_STATE_SCALES = {"gap_m": 1e-3, "velocity_m_s": 0.03, "pi_integral_V": 10.0}


def mpc(params: MPCParams, plant: DesignPlant) -> MPC:
    """The constrained MPC on the chain with its gap, current and voltage outputs at the design gap,
    the current box and the rail from ``DesignPlant.chain_limits``."""
    from maglev.sim.linear import chain_force_input, chain_voltage_input  # python-control: imported when designed

    gap = params.design_gap_m(plant)
    chain = plant.chain(gap, include_delay=params.include_command_delay, outputs=("gap_m", "current_A", "voltage_V"))
    limits = plant.chain_limits(gap)
    lin = plant.linearization(gap)
    delay = plant.command_delay_samples if params.include_command_delay else 0
    current_count_A = SensorParams().lsb_V / plant.params.sense_resistance_ohm
    design = design_mpc(
        chain.A,
        chain.B,
        chain.C,
        chain.D,
        plant.dt,
        voltage_input=chain_voltage_input(lin.A, lin.B, plant.dt, delay),
        disturbance_input=chain_force_input(lin.A, plant.dt, delay),
        state_scales=[_STATE_SCALES.get(name, 1.0) for name in chain.state_labels],
        operating_current_A=limits.operating_current_A,
        operating_voltage_V=limits.operating_voltage_V,
        voltage_limits_V=limits.voltage_V,
        current_limits_A=limits.current_command_A,
        gap_error_m=params.gap_error_mm * 1e-3,
        current_A=params.current_A,
        horizon=params.horizon_blocks,
        block=params.block_samples,
        process_noise_A=params.process_noise_A,
        disturbance_noise_A=params.disturbance_noise_A,
        measurement_noise_m=_gap_noise_m(params.measurement_noise_mm),
        current_noise_A=current_count_A / math.sqrt(12),
    )
    return MPC(design, gap, limits.operating_current_A, limits.operating_voltage_V, _post_reading_m(plant))


# Each factory's parameter schema, as the registry reads it (``factory.Params``).  Set with
# setattr: a type checker does not model attributes added to a function.
for _factory, _params in (
    (eimc, EIMCParams),
    (piv, PIVParams),
    (imc, IMCParams),
    (lqr, LQRParams),
    (mpc, MPCParams),
):
    setattr(_factory, PARAMS_ATTRIBUTE, _params)
del _factory, _params
