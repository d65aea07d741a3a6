"""The linearised closed loop of a controller that offers no ``linear_system()``, identified.

The controller itself is stepped in closed loop with the twin's linearisation (the chain
``sim.design.DesignPlant.chain``: current loop, amplifier, ZOH-sampled plant, command delay), a
discrete state space stepped here, twice from rest at the operating point x_b0: once
undisturbed and once with a current impulse d0 at the plant input at k = 0.  Their difference,
divided by d0, is the loop's impulse response to a plant-input disturbance d (exact for a
linear controller; for a nonlinear one, its small-signal response), whatever the controller's
resting command is:

    y_d[k], u_d[k],   k = 0 … N − 1        (gap [m/A] and the controller's command [A/A])

Their DFTs are the sensitivities of eqs. (15)–(16) on the DFT's frequency grid, and the loop
broken at the plant input follows from u = C_y·y, y = P·(u + d):

    S_yd(e^{jωT}) = Y_d(ω),   R_ud(e^{jωT}) = U_d(ω),   L = −C_y·P = −R_ud/(1 + R_ud)

Stability: the impulse response of a stable loop decays.  The loop is called stable when the
response's envelope has fallen below 1e-6 of its peak by the end of the record; the slowest
mode's |z| is estimated from the envelope's rate of decay (``_decay``).  N = 2¹⁵ samples
(32.8 s at 1 kHz) resolves modes down to about 0.4 rad/s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import control
import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A, measures_current
from maglev.controllers.watchdog import DEFAULT_LIMIT_S, StepWatchdog
from maglev.sim.failure import real_command

#: samples of the identification record
SAMPLES = 2**15
#: the impulse at the plant input [A]: small against the 0–3 A range, large against round-off
IMPULSE_A = 1e-3
#: a response that has not decayed below this fraction of its peak by the end is not stable
DECAYED = 1e-6
#: a deviation this large [m] is a diverged linear loop (the ball's whole travel is 14 mm)
LOST_M = 1.0


@dataclass(frozen=True)
class IdentifiedLoop:
    """The identified loop: impulse responses to d and their frequency responses (SI units)."""

    dt: float
    y_d: np.ndarray  # gap per unit of d [m/A]
    u_d: np.ndarray  # the controller's command per unit of d [A/A]
    omega_rad_s: np.ndarray  # the DFT's grid, 0 excluded, up to Nyquist
    s_yd: np.ndarray
    r_ud: np.ndarray
    spectral_radius: float
    stable: bool

    @property
    def loop(self) -> np.ndarray:
        """L = −R_ud/(1 + R_ud) on ``omega_rad_s`` (not finite for a diverged loop)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return -self.r_ud / (1 + self.r_ud)

    def loop_frd(self) -> control.FrequencyResponseData:
        return control.frd(self.loop, self.omega_rad_s, dt=self.dt)

    @property
    def loop_at_dc(self) -> complex:
        """L(0) = −R_ud(0)/(1 + R_ud(0)), R_ud(0) = Σ u_d (the DFT's bin 0); not finite for a
        controller with integral action (R_ud(0) = −1), whose loop grows without bound there."""
        r_0 = complex(np.sum(self.u_d))
        with np.errstate(invalid="ignore", divide="ignore"):
            return complex(-r_0 / (1 + r_0)) if 1 + r_0 != 0 else complex(math.inf)


def identify(
    controller,
    chain,
    gap_m: float,
    current_A: float,
    samples: int = SAMPLES,
    time_limit_s: float = DEFAULT_LIMIT_S,
    voltage_V: float = 0.0,
) -> IdentifiedLoop:
    """Identify ``controller``'s loop with ``chain`` (a discrete python-control system from the
    current command deviation to the gap deviation, its first output or the one named
    ``gap_m``) at (x_b0, I_c0) = (``gap_m``, ``current_A``).

    A controller that measures the current (``controllers.base.measures_current``) reads the
    chain's ``current_A`` and ``voltage_V`` outputs (``sim.linear.plant_chain``), about I_c0 and
    the operating voltage ``voltage_V``.  A controller step that does not return within
    ``time_limit_s`` raises ControllerTimeout (``controllers.watchdog``, in the main thread)."""
    system = control.ss(chain)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    labels = list(system.output_labels)
    rows = {"gap": labels.index("gap_m") if "gap_m" in labels else 0}
    if measures_current(controller):
        missing = [name for name in ("current_A", "voltage_V") if name not in labels]
        if missing:
            raise ValueError(f"identify: the controller measures the current; the chain lacks the outputs {missing}")
        rows |= {"current": labels.index("current_A"), "voltage": labels.index("voltage_V")}
    model = _Chain(A, B[:, 0], C, D[:, 0], rows, gap_m, current_A, voltage_V)
    dt = float(system.dt)
    with StepWatchdog(time_limit_s) as watch:
        quiet_y, quiet_u = _closed_loop(controller, model, samples, 0.0, watch)
        kicked_y, kicked_u = _closed_loop(controller, model, samples, IMPULSE_A, watch)
    with np.errstate(invalid="ignore"):  # inf − inf where both runs diverged: not a number, not stable
        y_d, u_d = (kicked_y - quiet_y) / IMPULSE_A, (kicked_u - quiet_u) / IMPULSE_A
    with np.errstate(invalid="ignore"):
        spectrum_y, spectrum_u = np.fft.rfft(y_d), np.fft.rfft(u_d)
    omega = 2 * math.pi * np.fft.rfftfreq(samples, dt)
    radius, stable = _decay(y_d)
    return IdentifiedLoop(
        dt=dt,
        y_d=y_d,
        u_d=u_d,
        omega_rad_s=omega[1:],
        s_yd=spectrum_y[1:],
        r_ud=spectrum_u[1:],
        spectral_radius=radius,
        stable=stable,
    )


@dataclass(frozen=True)
class _Chain:
    """The chain stepped by ``_closed_loop``: x⁺ = A·x + B·u, its readings C·x + D·u (rows by
    name), and the operating point they are deviations from."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    rows: dict[str, int]
    gap_m: float
    current_A: float
    voltage_V: float


def _closed_loop(controller, chain: _Chain, samples, impulse_A, watch: StepWatchdog):
    """The controller on the linear chain from rest at the operating point, an impulse at k = 0."""
    low, high = CURRENT_COMMAND_LIMITS_A
    gap_m, current_A = chain.gap_m, chain.current_A
    A, B, C_gap = chain.A, chain.B, chain.C[chain.rows["gap"]]
    measuring = "current" in chain.rows
    if measuring:
        C_current, (C_voltage, D_voltage) = (
            chain.C[chain.rows["current"]],
            (
                chain.C[chain.rows["voltage"]],
                float(chain.D[chain.rows["voltage"]]),
            ),
        )
    controller.reset(gap_m)
    x = np.zeros(A.shape[0])
    voltage = chain.voltage_V  # V[k − 1]: at rest, the operating voltage
    y_out, u_out = np.empty(samples), np.empty(samples)
    dt = controller.dt
    started, clock = watch.started, time.perf_counter
    for k in range(samples):
        y = float(C_gap @ x)
        started[0] = clock()
        if abs(y) >= LOST_M:
            command = math.inf
        elif measuring:
            command = real_command(controller.step(k * dt, gap_m, gap_m + y, current_A + float(C_current @ x), voltage))
        else:
            command = real_command(controller.step(k * dt, gap_m, gap_m + y))
        started[0] = math.inf
        if not math.isfinite(command):  # diverged: the rest of the record is unbounded
            y_out[k:], u_out[k:] = math.inf, math.inf
            break
        u = min(max(command, low), high) - current_A  # the current loop clamps the command
        y_out[k], u_out[k] = y, u
        kicked = u + (impulse_A if k == 0 else 0.0)
        if measuring:
            voltage = chain.voltage_V + float(C_voltage @ x) + D_voltage * kicked
        x = A @ x + B * kicked
    return y_out, u_out


def _decay(response: np.ndarray) -> tuple[float, bool]:
    """(ρ, whether the response decayed), from its envelope e[k] = max_{j ≥ k} |h[j]|.

    A decayed response (e below ``DECAYED`` of its peak by the end): ρ is e's rate of decay
    where it falls from 1e-3 to 1e-9 of the peak (above round-off).  One that has not
    decayed: ρ from the record's last half, which is ≥ 1 for a growing or sustained mode."""
    if not np.all(np.isfinite(response)):
        return math.inf, False
    envelope = np.maximum.accumulate(np.abs(response)[::-1])[::-1]
    peak = float(envelope[0])
    if peak == 0.0:
        return 0.0, True
    decayed = bool(envelope[-1] < DECAYED * peak)
    if decayed:
        span = np.flatnonzero((envelope < 1e-3 * peak) & (envelope > 1e-9 * peak))
    else:
        span = np.arange(len(response) // 2, len(response))
    if span.size < 2 or envelope[span[-1]] == 0.0:
        return 0.0, decayed
    slope = math.log(envelope[span[-1]] / envelope[span[0]]) / (span[-1] - span[0])
    radius = math.exp(slope)
    return float(radius), decayed and radius < 1.0
