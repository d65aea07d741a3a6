"""Conventional IMC (paper section 3), to show why it fails on an unstable plant.

Q = G̃₋⁻¹·f(s), f = 1/(λs + 1)ⁿ (eq. 9).  For G̃ = K/((τ₁s − 1)(τ₂s + 1))·e^(−θs) the
invertible part is the whole delay-free model, so n = 2 makes Q proper:

    Q(s) = (τ₁s − 1)(τ₂s + 1)/(K·(λs + 1)²)

Structure (Fig. 1), in deviations from (x_b0, I_c0):

    ỹ = z^(−n)·G̃*·u        the internal model, run open loop (ZOH-discretised G*)
    e = y − ỹ
    u = Q·(r − e)            I_cmd = I_c0 + u

With G = G̃ the loop is the open loop Q·G, and the internal model carries G's unstable pole
1/τ₁: any disturbance or mismatch excites it, and u grows without bound (the paper's claim).
"""

from __future__ import annotations

import math

from maglev.controllers.base import nearest_samples
from maglev.controllers.blocks import DelayLine, DiscreteTF


class ConventionalIMC:
    """The discrete conventional IMC of Fig. 1 (module docstring)."""

    def __init__(
        self,
        K: float,
        tau1_s: float,
        tau2_s: float,
        theta_s: float,
        lambda_s: float,
        dt: float,
        operating_gap_m: float,
        operating_current_A: float,
        method: str = "tustin",
    ):
        if not (math.isfinite(K) and K < 0):
            raise ValueError(f"IMC K = {K!r} m/A: must be negative")
        for name, value in (("tau1_s", tau1_s), ("tau2_s", tau2_s), ("lambda_s", lambda_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"IMC {name} = {value!r}: must be > 0")
        self.K, self.tau1_s, self.tau2_s, self.theta_s, self.lambda_s = K, tau1_s, tau2_s, theta_s, lambda_s
        self.dt = dt
        self.operating_gap_m = operating_gap_m
        self.operating_current_A = operating_current_A
        lam = lambda_s
        self.q = DiscreteTF([tau1_s * tau2_s, tau1_s - tau2_s, -1.0], [K * lam * lam, 2 * K * lam, K], dt, method)
        self.model = DiscreteTF([K], [tau1_s * tau2_s, tau1_s - tau2_s, -1.0], dt, "zoh")
        self.model_delay = DelayLine(nearest_samples(theta_s, dt))

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Zero state, or, with ``initial_gap_m``, at rest there with ỹ = y (e = 0): the same
        bumpless start as the EIMC's.  The model's rest is an unstable equilibrium."""
        y0 = 0.0 if initial_gap_m is None else initial_gap_m - self.operating_gap_m
        u0 = y0 / self.model.dc_gain() if y0 else 0.0
        self.q.reset(y0)  # its input r − e = y0
        self.model.reset(u0)
        self.model_delay.initial = y0
        self.model_delay.reset()

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float:
        y = gap_meas_m - self.operating_gap_m
        r = ref_m - self.operating_gap_m
        e = y - self.model_delay.step(self.model.peek())
        u = self.q.step(r - e)
        self.model.step(u)
        return self.operating_current_A + u

    def linear_system(self):
        """e = y − z⁻ⁿ·G*·u, u = Q·(r − e)."""
        import control

        from maglev.controllers.linear import block_system, delay_system

        dt = self.dt
        blocks = [
            block_system(self.q, "q_in", "u", "Q"),
            block_system(self.model, "u", "ym0", "G*"),
            delay_system(self.model_delay.n, dt, "ym0", "ym", "model_delay"),
            control.summing_junction(["y", "-ym"], "e", dt=dt, name="e_sum"),
            control.summing_junction(["r", "-e"], "q_in", dt=dt, name="q_sum"),
        ]
        return control.interconnect(
            blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="IMC"
        )
