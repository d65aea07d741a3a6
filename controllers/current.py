"""The PI current loop: Quanser's design, from overshoot and peak time.

Plant G_c(s) = K_c/(τ_c·s + 1), K_c = 1/(R_c + R_s), τ_c = L_c/(R_c + R_s).  With
ζ = |ln PO|/√(π² + ln² PO) and ω_n = π/(t_p·√(1 − ζ²)):

    K_p = (2ζω_n·τ_c − 1)/K_c  ≈ 220 V/A,   K_i = ω_n²·τ_c/K_c  ≈ 50 430 V/(A·s)

Law (discrete, at the control rate):

    i*[k] = clip(I_cmd[k], 0, 3 A)            (Quanser's command limit)
    e[k]  = i*[k] − I_meas[k]
    V[k]  = clip(K_p·e[k] + s[k], ±24 V),  s[k+1] = clip(s[k] + K_i·T·e[k], ±24 V)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A, PlantConstants, overshoot_damping
from maglev.controllers.blocks import ClampedIntegrator, saturate


@dataclass(frozen=True)
class CurrentLoopDesign:
    """PI gains of the current loop and the specification they came from."""

    kp_V_per_A: float
    ki_V_per_A_s: float
    overshoot: float
    peak_time_s: float
    zeta: float
    omega_n_rad_s: float

    def describe(self) -> tuple[dict, list[tuple[str, float, str]]]:
        """(the gains as JSON, table rows of name, value, unit) for ``maglev design current``."""
        gains = {
            "kp": self.kp_V_per_A,
            "ki": self.ki_V_per_A_s,
            "zeta": self.zeta,
            "omega_n_rad_s": self.omega_n_rad_s,
            "units": {"kp": "V/A", "ki": "V/(A·s)"},
        }
        rows = [
            ("Kp", self.kp_V_per_A, "V/A"),
            ("Ki", self.ki_V_per_A_s, "V/(A·s)"),
            ("ζ", self.zeta, ""),
            ("ωn", self.omega_n_rad_s, "rad/s"),
        ]
        return gains, rows


#: Quanser's specification of the current loop: 1.5 % overshoot, 15 ms peak time
SPEC_OVERSHOOT = 0.015
SPEC_PEAK_TIME_S = 0.015


def design_current_loop(
    plant: PlantConstants, overshoot: float = SPEC_OVERSHOOT, peak_time_s: float = SPEC_PEAK_TIME_S
) -> CurrentLoopDesign:
    """Quanser's pole-placement PI design for the coil (see the module docstring)."""
    if not (peak_time_s > 0):
        raise ValueError(f"peak_time_s = {peak_time_s!r}: must be > 0 s")
    zeta = overshoot_damping(overshoot)
    omega = math.pi / (peak_time_s * math.sqrt(1 - zeta**2))
    gain = 1 / plant.resistance_ohm
    tau = plant.inductance_H / plant.resistance_ohm
    return CurrentLoopDesign(
        kp_V_per_A=(2 * zeta * omega * tau - 1) / gain,
        ki_V_per_A_s=omega**2 * tau / gain,
        overshoot=overshoot,
        peak_time_s=peak_time_s,
        zeta=zeta,
        omega_n_rad_s=omega,
    )


class CurrentLoop:
    """The discrete PI current loop with its command limit, clamped integrator and ±V rail."""

    def __init__(
        self,
        design: CurrentLoopDesign,
        dt: float,
        voltage_limit_V: float = 24.0,
        current_limits_A: tuple[float, float] = CURRENT_COMMAND_LIMITS_A,
    ):
        if not (voltage_limit_V > 0):
            raise ValueError(f"voltage_limit_V = {voltage_limit_V!r}: must be > 0 V")
        self.design = design
        self.dt = dt
        self.voltage_limit_V = voltage_limit_V
        self.current_limits_A = current_limits_A
        self._kp = design.kp_V_per_A
        self.integrator = ClampedIntegrator(design.ki_V_per_A_s, dt, -voltage_limit_V, voltage_limit_V)

    def reset(self, initial_voltage_V: float = 0.0) -> None:
        """Zero error history; the integrator starts at ``initial_voltage_V`` (e.g. R·I_c0 to
        hold a levitating ball without a bump)."""
        self.integrator.initial = saturate(initial_voltage_V, -self.voltage_limit_V, self.voltage_limit_V)
        self.integrator.reset()

    def step(self, current_cmd_A: float, current_meas_A: float) -> float:
        """The amplifier's voltage command [V] for one period."""
        low, high = self.current_limits_A
        error = saturate(current_cmd_A, low, high) - current_meas_A
        limit = self.voltage_limit_V
        return saturate(self._kp * error + self.integrator.step(error), -limit, limit)

    def linear_system(self):
        """V = K_p·(i* − I_m) + K_i·T/(z − 1)·(i* − I_m)."""
        import control

        from maglev.controllers.linear import gain_system, integrator_system

        dt = self.dt
        blocks = [
            control.summing_junction(["i_star", "-i_meas"], "ie", dt=dt, name="ie_sum"),
            gain_system(self.design.kp_V_per_A, dt, "ie", "vp", "Kp_c"),
            integrator_system(self.integrator, "ie", "vi", "Ki_c"),
            control.summing_junction(["vp", "vi"], "V", dt=dt, name="V_sum"),
        ]
        return control.interconnect(
            blocks,
            inplist=["i_star", "i_meas"],
            outlist=["V"],
            inputs=["i_star", "i_meas"],
            outputs=["V"],
            name="current_loop",
        )
