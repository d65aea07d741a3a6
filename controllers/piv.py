"""PIV + feed-forward position control: Quanser's design, the paper's baseline [15].

Law (e = x_d − x_meas, v̂ the filtered velocity of the measured gap):

    I_cmd = K_ff·x_d + K_p·e + sat_{±1 A}(K_i·∫e dt) − K_v·v̂
    v̂ = x_meas · s·ω_f²/(s² + 2ζ_f·ω_f·s + ω_f²),   ω_f = 2π·75 rad/s, ζ_f = 0.9

Gains by pole placement at (x_b0, I_c0), closed-loop poles (s² + 2ζ_b·ω_b·s + ω_b²)(s + p₀),
ζ_b from the overshoot, ω_b = 4/(ζ_b·t_s) (2 % settling):

    K_p  = −(2·p₀·ζ_b·ω_b·x_b0 + ω_b²·x_b0 + 2g)·I_c0/(2·x_b0·g)   ≈ −194.2 A/m
    K_v  = −(p₀ + 2ζ_b·ω_b)·I_c0/(2g)                               ≈ −2.477 A·s/m
    K_i  = −p₀·ω_b²·I_c0/(2g)                                       ≈ −489.5 A/(m·s)
    K_ff = I_c0/x_b0                                                ≈ 142.93 A/m
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from maglev.controllers.base import DESIGN_GAP_M, PlantConstants, overshoot_damping
from maglev.controllers.blocks import ClampedIntegrator, DiscreteTF


@dataclass(frozen=True)
class VelocityFilter:
    """s·ω²/(s² + 2ζω·s + ω²): a derivative rolled off above ω (the paper's K3 shape, eq. 36)."""

    omega_rad_s: float = 2 * math.pi * 75
    zeta: float = 0.9

    def __post_init__(self):
        if not (self.omega_rad_s > 0 and self.zeta > 0):
            raise ValueError(f"velocity filter ω = {self.omega_rad_s!r} rad/s, ζ = {self.zeta!r}: both must be > 0")

    @property
    def num(self) -> list[float]:
        return [self.omega_rad_s**2, 0.0]

    @property
    def den(self) -> list[float]:
        return [1.0, 2 * self.zeta * self.omega_rad_s, self.omega_rad_s**2]


@dataclass(frozen=True)
class PIVDesign:
    """PIV + feed-forward gains (SI) and the specification they came from."""

    kp_A_per_m: float
    ki_A_per_m_s: float
    kv_A_s_per_m: float
    kff_A_per_m: float
    gap_m: float
    overshoot: float
    settling_time_s: float
    p0_rad_s: float
    velocity_filter: VelocityFilter
    integrator_limit_A: float


def design_piv(
    plant: PlantConstants,
    gap_m: float = DESIGN_GAP_M,
    overshoot: float = 0.05,
    settling_time_s: float = 0.3,
    p0_rad_s: float = 30.0,
    velocity_filter: VelocityFilter = VelocityFilter(),
    integrator_limit_A: float = 1.0,
) -> PIVDesign:
    """Quanser's pole-placement PIV design at the gap ``gap_m`` (module docstring)."""
    if not (0 < gap_m <= plant.travel_m):
        raise ValueError(f"gap_m = {gap_m!r}: must be in (0, {plant.travel_m}] m")
    for name, value in (
        ("settling_time_s", settling_time_s),
        ("p0_rad_s", p0_rad_s),
        ("integrator_limit_A", integrator_limit_A),
    ):
        if not (value > 0):
            raise ValueError(f"{name} = {value!r}: must be > 0")
    zeta = overshoot_damping(overshoot)
    omega = 4 / (zeta * settling_time_s)
    g = plant.gravity_m_s2
    current = plant.equilibrium_current_A(gap_m)
    return PIVDesign(
        kp_A_per_m=-(2 * p0_rad_s * zeta * omega * gap_m + omega**2 * gap_m + 2 * g) * current / (2 * gap_m * g),
        ki_A_per_m_s=-p0_rad_s * omega**2 * current / (2 * g),
        kv_A_s_per_m=-(p0_rad_s + 2 * zeta * omega) * current / (2 * g),
        kff_A_per_m=current / gap_m,
        gap_m=gap_m,
        overshoot=overshoot,
        settling_time_s=settling_time_s,
        p0_rad_s=p0_rad_s,
        velocity_filter=velocity_filter,
        integrator_limit_A=integrator_limit_A,
    )


class PIV:
    """The discrete PIV + feed-forward law (module docstring); forward-Euler integral."""

    def __init__(self, design: PIVDesign, dt: float, method: str = "tustin"):
        self.design = design
        self.dt = dt
        f = design.velocity_filter
        self.velocity = DiscreteTF(f.num, f.den, dt, method)
        limit = design.integrator_limit_A
        self.integrator = ClampedIntegrator(design.ki_A_per_m_s, dt, -limit, limit)
        self._kp, self._kv, self._kff = design.kp_A_per_m, design.kv_A_s_per_m, design.kff_A_per_m

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Zero integral; with ``initial_gap_m``, the velocity filter starts at rest there."""
        self.velocity.reset(0.0 if initial_gap_m is None else initial_gap_m)
        self.integrator.reset()

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        error = ref_m - gap_meas_m
        velocity = self.velocity.step(gap_meas_m)
        return self._kff * ref_m + self._kp * error + self.integrator.step(error) - self._kv * velocity

    #: the law as ``step`` evaluates it, in its order, and ``reset`` (what ``describe`` prints):
    #: a client that does these float64 operations in this order reproduces the law bit for bit
    LAW = (
        "e = r - y",
        "v = b0*y + z1;  z1 = b1*y - a1*v + z2;  z2 = b2*y - a2*v  (the velocity filter: num_z, den_z; DF2T)",
        "u = ((kff*r + kp*e) + i) - kv*v",
        "i = min(max(i + ki*dt*e, -limit_A), limit_A)  (after u: forward Euler, u[k] uses i[k])",
    )
    RESET = (
        "i = initial_A",
        "at rest at the starting gap y0 (START's gap): v0 = ((b0 + b1) + b2)/((a0 + a1) + a2)*y0; "
        "z2 = b2*y0 - a2*v0; z1 = z2 + (b1*y0 - a1*v0)  (all zero if y0 = 0)",
    )

    def describe(self) -> tuple[dict, list[tuple[str, float, str]]]:
        """(the gains as JSON, table rows of name, value, unit) for ``maglev design piv``: every
        constant a client needs to reproduce the law exactly, and the law's order (``LAW``, ``RESET``)."""
        d = self.design
        integrator = self.integrator
        gains = {
            "kp": d.kp_A_per_m,
            "ki": d.ki_A_per_m_s,
            "kv": d.kv_A_s_per_m,
            "kff": d.kff_A_per_m,
            "gap_m": d.gap_m,
            "velocity_filter": {"omega": d.velocity_filter.omega_rad_s, "zeta": d.velocity_filter.zeta},
            "discrete": {"velocity_filter": self.velocity.coefficients()},
            "integrator": {"limit_A": integrator.high, "initial_A": integrator.initial},
            "law": list(self.LAW),
            "reset": list(self.RESET),
            "units": {"kp": "A/m", "ki": "A/(m·s)", "kv": "A·s/m", "kff": "A/m", "limit_A": "A", "initial_A": "A"},
        }
        rows = [
            ("Kp", d.kp_A_per_m, "A/m"),
            ("Ki", d.ki_A_per_m_s, "A/(m·s)"),
            ("Kv", d.kv_A_s_per_m, "A·s/m"),
            ("Kff", d.kff_A_per_m, "A/m"),
            ("integral limit", integrator.high, "A"),
        ]
        return gains, rows

    def linear_system(self):
        """u = K_ff·r + K_p·(r − y) + K_i·T/(z − 1)·(r − y) − K_v·F(z)·y."""
        import control

        from maglev.controllers.linear import block_system, gain_system, integrator_system

        dt = self.dt
        d = self.design
        blocks = [
            control.summing_junction(["r", "-y"], "e", dt=dt, name="e_sum"),
            gain_system(d.kff_A_per_m, dt, "r", "ff", "Kff"),
            gain_system(d.kp_A_per_m, dt, "e", "p", "Kp"),
            integrator_system(self.integrator, "e", "i", "Ki"),
            block_system(self.velocity, "y", "vel", "velocity_filter"),
            gain_system(d.kv_A_s_per_m, dt, "vel", "kv_out", "Kv"),
            control.summing_junction(["ff", "p", "i", "-kv_out"], "u", dt=dt, name="u_sum"),
        ]
        return control.interconnect(
            blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="PIV"
        )
