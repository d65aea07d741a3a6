"""A feedback-linearising position controller for the Quanser MAGLEV.

The ball obeys M·ẍ = M·g − K_m·I²/(2·x²) (x the gap, positive down).  Choosing the current

    I = x̂·√(2·M·(g − a)/K_m)

makes ẍ = a exactly, whatever the gap: the nonlinear plant becomes a double integrator.  The
desired acceleration a tracks the reference with PID on the error e = r − x̂ (x̂ the measured
gap, filtered) and the reference's own acceleration is not needed for eq. (37)'s slow pattern:

    a = K_p·e + K_d·(ṙ − v̂) + K_i·∫e dt,   K_p = ω²(1 + 2ζ·p),  K_d = ω(2ζ + p/ω) … (pole placement
                                                  of (s² + 2ζωs + ω²)(s + pω) on the double integrator)

v̂ and ṙ come from first-order filtered derivatives (time constant τ_f).  The current loop lags
the command by about 10 ms, which the pole placement ignores: ω is kept well below it.
The law is nonlinear and declares no linear_system(): the twin identifies its loop.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class FeedbackLinearisingParams(BaseModel):
    """The design: closed-loop poles (s² + 2ζωs + ω²)(s + p·ω) of the linearised error."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    omega_rad_s: float = Field(25.0, gt=0, le=60, description="natural frequency ω of the error dynamics [rad/s]")
    zeta: float = Field(0.9, gt=0, description="damping ratio ζ")
    integral_pole: float = Field(0.5, gt=0, description="the integral pole p·ω, as a fraction p of ω")
    derivative_filter_s: float = Field(0.005, gt=0, description="τ_f of the derivative filters [s]")


class FeedbackLinearising:
    """I = x̂·√(2M(g − a)/K_m) with a from PID pole placement (module docstring)."""

    Params = FeedbackLinearisingParams
    label = "FLC"

    def __init__(self, params: FeedbackLinearisingParams, plant):
        self.params = params
        self.dt = plant.dt
        constants = plant.params
        self._gain = 2 * constants.mass_kg / constants.km
        self._g = constants.gravity_m_s2
        w, z, p = params.omega_rad_s, params.zeta, params.integral_pole
        # (s² + 2ζωs + ω²)(s + pω) = s³ + K_d s² + K_p s + K_i on ẍ = a
        self.kd = w * (2 * z + p)
        self.kp = w * w * (1 + 2 * z * p)
        self.ki = p * w**3
        self._alpha = self.dt / (params.derivative_filter_s + self.dt)  # filtered derivative, backward Euler
        self.reset()

    def reset(self, initial_gap_m: float | None = None) -> None:
        gap = 0.0 if initial_gap_m is None else initial_gap_m
        self._last_y = self._last_r = gap
        self._velocity = self._ref_rate = self._integral = 0.0

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        a_f = self._alpha
        self._velocity += a_f * ((gap_meas_m - self._last_y) / self.dt - self._velocity)
        self._ref_rate += a_f * ((ref_m - self._last_r) / self.dt - self._ref_rate)
        self._last_y, self._last_r = gap_meas_m, ref_m
        error = ref_m - gap_meas_m
        accel = self.kp * error + self.kd * (self._ref_rate - self._velocity) + self.ki * self._integral
        # the law needs g − a > 0 (the magnet only pulls); beyond, the command is the 0 A floor
        lift = self._g - accel
        current = gap_meas_m * math.sqrt(self._gain * lift) if lift > 0 and gap_meas_m > 0 else 0.0
        if 0.0 < current < 3.0:  # anti-windup: integrate only while the command is inside 0–3 A
            self._integral += self.dt * error
        return current
