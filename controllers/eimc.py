"""Enhanced internal model control (paper section 4), with four compensators K0–K3.

Model (eq. 18): G*(s) = K/((τ₁s − 1)(τ₂s + 1)), plant G = G*·e^(−θs), K < 0 for the MAGLEV.

Compensators (eqs. 19–26):

    K0 = (2/K)·(τ₁s + 1)                      stabilises G*: P* = G*/(1 + G*·K0) (eqs. 19–21)
    K1 = (τ₁s + 1)/(K·(λs + 1))               the IMC controller on P* (eq. 22)
    K2 = K_c·(τ_c·s + 1)                      stabilises the delayed plant (eqs. 23–25)
    K3 = K_p·ω²s/(s² + 2δω·s + ω²)            rejects noise and mismatch (eq. 26)

    K_c = (1/K)·(0.53/(θ₂/τ₁) + 0.75)    if θ₂/τ₁ ≤ 0.7          (eq. 24)
        = (1/K)·(0.51/(θ₂/τ₁) + 0.683)   if 0.7 < θ₂/τ₁ ≤ 1.5
    τ_c = (0.426·θ₂/τ₁ − 0.014)·τ₁ + τ₂                           (eq. 25)

Corrections to the paper: eq. (33)'s 0.175 s is τ₁ = 0.0175 s (only K0 = (2/K)(τ₁s + 1) turns
(τ₁s − 1)(τ₂s + 1) into (τ₁s + 1)(τ₂s + 1), eq. 21); eq. (35) follows from θ = 10 ms, not
the 1 ms of eq. (32).  The design therefore keeps two delays: θ, the model delay of the
structure (eq. 32: 1 ms), and θ₂, the delay K2's tuning rule is evaluated at (eq. 35: 10 ms;
by default θ₂ = θ).  The distinction matters: on the twin at 1 kHz, eq. (24) at θ₂ = 1 ms
gives K_c = −1430 A/m, which destabilises the loop once the plant has the one-sample delay
that θ = 1 ms models; θ₂ = 10 ms gives the paper's −240 A/m, which is stable.

Structure (Fig. 3), in deviations from the operating point (x_b0, I_c0), derived so that
eq. (10) holds exactly (``docs/eimc.md``):

    e    = y − y_m              plant/model mismatch
    v    = K1·(r − e)
    y_m0 = P*·v                 the stabilised internal model
    u_m  = v − K0·y_m0          the input the model G* sees
    y_m  = z^(−n)·y_m0          the model delay, n = ⌊θ/T + ½⌋ samples
    u    = u_m − K2·e − K3·y    I_cmd = I_c0 + u

The stabilised model P* is realised as Fig. 3 draws it: the model G* in a loop with K0,
y_m0 = G*·u_m, u_m = v − K0·y_m0.

Derivative filters (the paper says they are needed, not which): K0 and K2 are realised as
K·(τs + 1)/(τ_f·s + 1) with τ_f = 1/ω of K3's filter (2.12 ms at 75 Hz), so every derivative
in the controller rolls off at the frequency the paper chose for noise.

Discretisation: G* by ZOH, so the internal model is exactly the sampled plant model (the
plant's input is held too) and is strictly proper: y_m0[k] is known before u_m[k], and the
model loop has no algebraic loop.  K0–K3 by Tustin (a parameter).  Both keep DC gains, so
P*·K1 = 1 at DC exactly and the structure's integral action is preserved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np

from maglev.controllers.base import nearest_samples
from maglev.controllers.blocks import DelayLine, DiscreteTF

if TYPE_CHECKING:
    import control

#: θ/τ₁ ≤ this is the domain of eq. (24)
THETA_RATIO_MAX = 1.5
#: The paper's delays: the model's θ (eq. 32) and the θ its K2 was tuned at (eq. 35) [s]
PAPER_THETA_S = 0.001
PAPER_K2_THETA_S = 0.010


@dataclass(frozen=True)
class EIMCDesign:
    """The four compensators, as eqs. (18)–(26) define them (SI units).

    Attributes
    ----------
    K : model gain of eq. (18) [m/A] (negative for the MAGLEV).
    tau1_s, tau2_s : the model's unstable and stable time constants.
    theta_s : the model delay θ of the structure.
    k2_theta_s : the delay θ₂ at which K2's rule, eqs. (24)–(25), is evaluated.
    lambda_s : the IMC filter's time constant λ (the tuning parameter).
    k3_gain : K_p of K3 [A·s/m]; k3_omega_rad_s, k3_zeta: ω and δ of its filter.
    derivative_filter_s : τ_f of the K0 and K2 derivative filters.
    k2_gain_override, k2_tau_override_s : K2's (K_c, τ_c) chosen another way (e.g. by the H∞
        optimisation of eq. 17) instead of eqs. (24)–(25); None: the rule.
    """

    K: float
    tau1_s: float
    tau2_s: float
    theta_s: float
    k2_theta_s: float
    lambda_s: float
    k3_gain: float
    k3_omega_rad_s: float
    k3_zeta: float
    derivative_filter_s: float
    k2_gain_override: float | None = None
    k2_tau_override_s: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.K) and self.K < 0):
            raise ValueError(f"EIMC K = {self.K!r} m/A: must be negative (eq. 32's K = −0.007)")
        for name in ("tau1_s", "tau2_s", "lambda_s", "k3_omega_rad_s", "k3_zeta", "derivative_filter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EIMC {name} = {value!r}: must be > 0")
        if self.k2_gain_override is not None and not (
            math.isfinite(self.k2_gain_override) and self.k2_gain_override < 0
        ):
            raise ValueError(f"EIMC k2_gain_override = {self.k2_gain_override!r} A/m: must be negative, like K")
        if self.k2_tau_override_s is not None and not (
            math.isfinite(self.k2_tau_override_s) and self.k2_tau_override_s > 0
        ):
            raise ValueError(f"EIMC k2_tau_override_s = {self.k2_tau_override_s!r} s: must be > 0 s")
        if not (math.isfinite(self.theta_s) and self.theta_s >= 0):
            raise ValueError(f"EIMC theta_s = {self.theta_s!r}: the model delay must be ≥ 0 s")
        ratio = self.k2_theta_s / self.tau1_s
        if not (math.isfinite(ratio) and 0 < ratio <= THETA_RATIO_MAX):
            raise ValueError(
                f"EIMC k2_theta_s: θ/τ₁ = {self.k2_theta_s!r} s/{self.tau1_s!r} s = {ratio:.4g}: eq. (24) is "
                f"defined only for 0 < θ/τ₁ ≤ {THETA_RATIO_MAX}, i.e. 0 < θ ≤ "
                f"{THETA_RATIO_MAX * self.tau1_s * 1e3:.4g} ms"
            )

    # ---- gains, eqs. (19)–(26) -------------------------------------------------------------
    @property
    def k0_gain(self) -> float:
        """2/K [A/m] (eq. 33: −285.92)."""
        return 2 / self.K

    @property
    def k1_gain(self) -> float:
        """1/K [A/m] (eq. 34: −1/0.007)."""
        return 1 / self.K

    @property
    def k2_gain(self) -> float:
        """K_c of eq. (24) [A/m] (eq. 35: −239.92 at θ = 10 ms), unless overridden."""
        if self.k2_gain_override is not None:
            return self.k2_gain_override
        ratio = self.k2_theta_s / self.tau1_s
        if ratio <= 0.7:
            return (0.53 / ratio + 0.75) / self.K
        return (0.51 / ratio + 0.683) / self.K

    @property
    def k2_tau_s(self) -> float:
        """τ_c of eq. (25) [s] (eq. 35: 0.0215 at θ = 10 ms), unless overridden."""
        if self.k2_tau_override_s is not None:
            return self.k2_tau_override_s
        return (0.426 * self.k2_theta_s / self.tau1_s - 0.014) * self.tau1_s + self.tau2_s

    # ---- continuous transfer functions (what the discrete blocks are made from) ------------
    def g_star(self) -> control.TransferFunction:
        """G* = K/((τ₁s − 1)(τ₂s + 1)) (eq. 18)."""
        return _tf([self.K], [self.tau1_s * self.tau2_s, self.tau1_s - self.tau2_s, -1.0])

    def k0(self) -> control.TransferFunction:
        return _tf([self.k0_gain * self.tau1_s, self.k0_gain], [self.derivative_filter_s, 1.0])

    def k1(self) -> control.TransferFunction:
        return _tf([self.k1_gain * self.tau1_s, self.k1_gain], [self.lambda_s, 1.0])

    def k2(self) -> control.TransferFunction:
        return _tf([self.k2_gain * self.k2_tau_s, self.k2_gain], [self.derivative_filter_s, 1.0])

    def k3(self) -> control.TransferFunction:
        w, z = self.k3_omega_rad_s, self.k3_zeta
        return _tf([self.k3_gain * w**2, 0.0], [1.0, 2 * z * w, w**2])

    def p_star(self) -> control.TransferFunction:
        """P* = G*/(1 + G*·K0), with the filtered K0 (eqs. 12, 19)."""
        import control

        return control.minreal(control.feedback(self.g_star(), self.k0()), verbose=False)

    def as_dict(self) -> dict:
        """The gains in the form of eqs. (33)–(36), for ``maglev design``."""
        return {
            "K0": {"gain": self.k0_gain, "tau": self.tau1_s, "filter_tau": self.derivative_filter_s},
            "K1": {"gain": self.k1_gain, "tau": self.tau1_s, "lambda": self.lambda_s},
            "K2": {
                "gain": self.k2_gain,
                "tau": self.k2_tau_s,
                "filter_tau": self.derivative_filter_s,
                "theta_s": self.k2_theta_s,
            },
            "K3": {"gain": self.k3_gain, "omega": self.k3_omega_rad_s, "zeta": self.k3_zeta},
            "theta_s": self.theta_s,
            "model": {"K": self.K, "tau1": self.tau1_s, "tau2": self.tau2_s},
        }


def _tf(num, den):
    """A python-control transfer function (imported when a design is made, not with the module)."""
    import control

    return control.tf(num, den)


def design_eimc(
    K: float,
    tau1_s: float,
    tau2_s: float,
    theta_s: float,
    lambda_s: float = 0.2,
    kp: float = -1.3,
    omega_rad_s: float = 2 * math.pi * 75,
    delta: float = 0.9,
    k2_theta_s: float | None = None,
    derivative_filter_s: float | None = None,
    k2_gain: float | None = None,
    k2_tau_s: float | None = None,
) -> EIMCDesign:
    """K0–K3 from the model (K, τ₁, τ₂, θ), λ and K3's (K_p, ω, δ) (eqs. 18–26).

    K2's rule is evaluated at ``k2_theta_s`` (default θ), unless ``k2_gain``/``k2_tau_s``
    give K2 directly; the derivative filter defaults to τ_f = 1/ω.  Raises ValueError outside
    eq. (24)'s domain.
    """
    return EIMCDesign(
        K=K,
        tau1_s=tau1_s,
        tau2_s=tau2_s,
        theta_s=theta_s,
        k2_theta_s=theta_s if k2_theta_s is None else k2_theta_s,
        lambda_s=lambda_s,
        k3_gain=kp,
        k3_omega_rad_s=omega_rad_s,
        k3_zeta=delta,
        derivative_filter_s=1 / omega_rad_s if derivative_filter_s is None else derivative_filter_s,
        k2_gain_override=k2_gain,
        k2_tau_override_s=k2_tau_s,
    )


class BallLinearization(Protocol):
    """What eq. (18)'s model is read from (``twin.linearize.Linearization`` is one)."""

    @property
    def ball_poles_rad_s(self) -> tuple[float, float]: ...

    @property
    def gain_m_per_A(self) -> float: ...


class PlantModel(TypedDict):
    """Eq. (18)'s G* = K/((τ₁s − 1)(τ₂s + 1)): K [m/A], τ₁ and τ₂ [s] (keywords of the designs)."""

    K: float
    tau1_s: float
    tau2_s: float


def model_from_linearization(lin: BallLinearization) -> PlantModel:
    """(K, τ₁, τ₂) of eq. (18) from the twin's linearisation (``twin.linearize.Linearization``).

    G* = K/((τ₁s − 1)(τ₂s + 1)) = −K_b·ω²/(s² − ω²) gives K = −K_b, τ₁ = 1/p₊, τ₂ = −1/p₋.
    """
    low, high = lin.ball_poles_rad_s
    return {"K": -lin.gain_m_per_A, "tau1_s": 1 / high, "tau2_s": -1 / low}


def _tf_block(tf: control.TransferFunction, dt: float, method: str) -> DiscreteTF:
    return DiscreteTF(tf.num[0][0], tf.den[0][0], dt, method)


class EIMC:
    """The discrete EIMC of Fig. 3 (module docstring), stepping on measured gaps.

    Parameters
    ----------
    design : the compensators.
    dt : sample period [s].
    operating_gap_m, operating_current_A : (x_b0, I_c0), the point the deviations are from.
    method : discretisation of K0–K3 (default Tustin); G* is always discretised by ZOH.
    """

    def __init__(
        self, design: EIMCDesign, dt: float, operating_gap_m: float, operating_current_A: float, method: str = "tustin"
    ):
        self.design = design
        self.dt = dt
        self.operating_gap_m = operating_gap_m
        self.operating_current_A = operating_current_A
        self.delay_n = nearest_samples(design.theta_s, dt)
        self.k0 = _tf_block(design.k0(), dt, method)
        self.k1 = _tf_block(design.k1(), dt, method)
        self.k2 = _tf_block(design.k2(), dt, method)
        self.k3 = _tf_block(design.k3(), dt, method)
        self.g_star = _tf_block(design.g_star(), dt, "zoh")
        self.model_delay = DelayLine(self.delay_n)
        self.reset()

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Zero state, or, with ``initial_gap_m``, at rest there (a bumpless start).

        At rest with r = y = y0 (deviations) and the model agreeing with the plant (e = 0):
        y_m0 = y_m = y0, v = K1(1)·y0 = y0/K, u_m = y0/G*(1) = −y0/K and u = u_m, which
        is the linear model's equilibrium current at y0 (2.0 A on the post).  The reference
        is assumed to start at the same gap.
        """
        if initial_gap_m is None:
            for block in (self.k0, self.k1, self.k2, self.k3, self.g_star):
                block.reset()
            self.model_delay.initial = 0.0
            self.model_delay.reset()
            return
        y0 = initial_gap_m - self.operating_gap_m
        self.k1.reset(y0)  # its input r − e = y0
        self.g_star.reset(y0 / self.g_star.dc_gain())  # its input u_m, whose output is y0
        self.k0.reset(y0)
        self.k2.reset(0.0)  # e = 0
        self.k3.reset(y0)
        self.model_delay.initial = y0
        self.model_delay.reset()

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        y = gap_meas_m - self.operating_gap_m
        r = ref_m - self.operating_gap_m
        y_m0 = self.g_star.peek()
        y_m = self.model_delay.step(y_m0)
        e = y - y_m
        v = self.k1.step(r - e)
        u_m = v - self.k0.step(y_m0)
        self.g_star.step(u_m)
        u = u_m - self.k2.step(e) - self.k3.step(y)
        return self.operating_current_A + u

    def describe(self) -> tuple[dict, list[tuple[str, float, str]]]:
        """(the gains as JSON, table rows of name, value, unit) for ``maglev design eimc``."""
        d = self.design
        gains = d.as_dict() | {
            "model_delay_samples": self.delay_n,
            "operating_gap_m": self.operating_gap_m,
            "operating_current_A": self.operating_current_A,
            "discrete": {name: getattr(self, name).coefficients() for name in ("k0", "k1", "k2", "k3", "g_star")},
            "law": [
                "y = gap_meas - operating_gap_m;  r = ref - operating_gap_m  (deviations)",
                "y_m0 = G*'s output before its input (G* discretised by ZOH: strictly proper)",
                "y_m = y_m0 delayed model_delay_samples samples;  e = y - y_m",
                "v = K1(r - e);  u_m = v - K0(y_m0);  then G* steps with u_m",
                "u = u_m - K2(e) - K3(y);  I_cmd = operating_current_A + u",
                "each block: direct form II transposed of its num_z/den_z (as the PIV's filter)",
            ],
            "reset": [
                "at rest at the starting gap, y0 = gap0 - operating_gap_m: K1, K0, K3 at rest with input y0, "
                "K2 with input 0, G* with input y0/G*(1), the delay line full of y0"
            ],
            "units": {"gain": "A/m (K3: A·s/m)", "tau": "s", "omega": "rad/s"},
        }
        rows = [
            ("K0 gain (2/K)", d.k0_gain, "A/m"),
            ("K0 τ", d.tau1_s, "s"),
            ("K1 gain (1/K)", d.k1_gain, "A/m"),
            ("K1 τ", d.tau1_s, "s"),
            ("K1 λ", d.lambda_s, "s"),
            ("K2 Kc", d.k2_gain, "A/m"),
            ("K2 τc", d.k2_tau_s, "s"),
            ("K2 θ", d.k2_theta_s, "s"),
            ("K3 Kp", d.k3_gain, "A·s/m"),
            ("K3 ω", d.k3_omega_rad_s, "rad/s"),
            ("K3 δ", d.k3_zeta, ""),
            ("derivative filter τf", d.derivative_filter_s, "s"),
            ("model delay θ", d.theta_s, "s"),
            ("model delay", self.delay_n, "samples"),
        ]
        return gains, rows

    def linear_system(self):
        """Fig. 3 as implemented: e = y − y_m, v = K1(r − e), u_m = v − K0·y_m0, y_m0 = G*·u_m,
        y_m = z⁻ⁿy_m0, u = u_m − K2·e − K3·y."""
        import control

        from maglev.controllers.linear import block_system, delay_system

        dt = self.dt
        blocks = [
            block_system(self.k1, "k1_in", "v", "K1"),
            block_system(self.g_star, "u_m", "y_m0", "G*"),
            delay_system(self.delay_n, dt, "y_m0", "y_m", "model_delay"),
            block_system(self.k0, "y_m0", "k0_out", "K0"),
            block_system(self.k2, "e", "k2_out", "K2"),
            block_system(self.k3, "y", "k3_out", "K3"),
            control.summing_junction(["y", "-y_m"], "e", dt=dt, name="e_sum"),
            control.summing_junction(["r", "-e"], "k1_in", dt=dt, name="k1_sum"),
            control.summing_junction(["v", "-k0_out"], "u_m", dt=dt, name="u_m_sum"),
            control.summing_junction(["u_m", "-k2_out", "-k3_out"], "u", dt=dt, name="u_sum"),
        ]
        return control.interconnect(
            blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="EIMC"
        )


def eq10(design: EIMCDesign, plant, s, model_delay_s: float | None = None, model=None):
    """Eq. (10)'s r→y and d→y responses at the complex frequencies ``s``, for plant ``plant``.

        Δ    = (1 + G*K0)(1 + G·K2) + K1·(G − G*e^(−θs)) + G·K3·(1 + G*K0 − K1·G*e^(−θs))
        y/r  = G·K1·(1 + K2·G*e^(−θs))/Δ
        y/d  = G·(1 + G*K0 − K1·G*e^(−θs))/Δ

    ``plant`` is G, a callable of s (with its own delay, if any); ``model`` is G* (default:
    the design's eq. 18); θ defaults to the design's model delay.  The compensators are the
    continuous ones, derivative filters included.
    """
    s = np.asarray(s, dtype=complex)
    theta = design.theta_s if model_delay_s is None else model_delay_s
    G = plant(s)
    Gs = (design.g_star() if model is None else model)(s)
    K0, K1, K2, K3 = (tf(s) for tf in (design.k0(), design.k1(), design.k2(), design.k3()))
    Gs_delayed = Gs * np.exp(-theta * s)
    delta = (1 + Gs * K0) * (1 + G * K2) + K1 * (G - Gs_delayed) + G * K3 * (1 + Gs * K0 - K1 * Gs_delayed)
    return G * K1 * (1 + K2 * Gs_delayed) / delta, G * (1 + Gs * K0 - K1 * Gs_delayed) / delta
