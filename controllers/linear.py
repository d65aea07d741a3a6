"""The implemented controllers as python-control systems, for analysis.

Each system is assembled from the very coefficients the controller steps with (its blocks'
``num_z``/``den_z``), so an analysis of it is an analysis of the implementation.  Signals are
deviations from the operating point: inputs ``r`` (reference) and ``y`` (measured gap),
output ``u`` (current command).  Saturations are left out (the linear regime).
"""

from __future__ import annotations

import control
import numpy as np

from controllers.blocks import ClampedIntegrator, DiscreteTF
from controllers.current import CurrentLoop
from controllers.eimc import EIMC
from controllers.imc import ConventionalIMC
from controllers.piv import PIV


def block_system(block: DiscreteTF, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """b(z⁻¹)/a(z⁻¹) as a discrete transfer function in z (equal lengths: same coefficients)."""
    return control.tf(block.num_z, block.den_z, block.dt, inputs=inputs, outputs=outputs, name=name)


def delay_system(n: int, dt: float, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """z⁻ⁿ."""
    return control.tf([1.0], [1.0] + [0.0] * n, dt, inputs=inputs, outputs=outputs, name=name)


def integrator_system(integ: ClampedIntegrator, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """K·T/(z − 1), the forward-Euler integrator inside its clamps."""
    return control.tf([integ.gain * integ.dt], [1.0, -1.0], integ.dt, inputs=inputs, outputs=outputs, name=name)


def _gain(k: float, dt: float, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    return control.tf([k], [1.0], dt, inputs=inputs, outputs=outputs, name=name)


def eimc_system(c: EIMC) -> control.InterconnectedSystem:
    """Fig. 3 as implemented: e = y − y_m, v = K1(r − e), u_m = v − K0·y_m0, y_m0 = G*·u_m,
    y_m = z⁻ⁿy_m0, u = u_m − K2·e − K3·y."""
    dt = c.dt
    blocks = [
        block_system(c.k1, "k1_in", "v", "K1"),
        block_system(c.g_star, "u_m", "y_m0", "G*"),
        delay_system(c.delay_n, dt, "y_m0", "y_m", "model_delay"),
        block_system(c.k0, "y_m0", "k0_out", "K0"),
        block_system(c.k2, "e", "k2_out", "K2"),
        block_system(c.k3, "y", "k3_out", "K3"),
        control.summing_junction(["y", "-y_m"], "e", dt=dt, name="e_sum"),
        control.summing_junction(["r", "-e"], "k1_in", dt=dt, name="k1_sum"),
        control.summing_junction(["v", "-k0_out"], "u_m", dt=dt, name="u_m_sum"),
        control.summing_junction(["u_m", "-k2_out", "-k3_out"], "u", dt=dt, name="u_sum"),
    ]
    return control.interconnect(blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="EIMC")


def piv_system(c: PIV) -> control.InterconnectedSystem:
    """u = K_ff·r + K_p·(r − y) + K_i·T/(z − 1)·(r − y) − K_v·F(z)·y."""
    dt = c.dt
    d = c.design
    blocks = [
        control.summing_junction(["r", "-y"], "e", dt=dt, name="e_sum"),
        _gain(d.kff_A_per_m, dt, "r", "ff", "Kff"),
        _gain(d.kp_A_per_m, dt, "e", "p", "Kp"),
        integrator_system(c.integrator, "e", "i", "Ki"),
        block_system(c.velocity, "y", "vel", "velocity_filter"),
        _gain(d.kv_A_s_per_m, dt, "vel", "kv_out", "Kv"),
        control.summing_junction(["ff", "p", "i", "-kv_out"], "u", dt=dt, name="u_sum"),
    ]
    return control.interconnect(blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="PIV")


def imc_system(c: ConventionalIMC) -> control.InterconnectedSystem:
    """e = y − z⁻ⁿ·G*·u, u = Q·(r − e)."""
    dt = c.dt
    blocks = [
        block_system(c.q, "q_in", "u", "Q"),
        block_system(c.model, "u", "ym0", "G*"),
        delay_system(c.model_delay.n, dt, "ym0", "ym", "model_delay"),
        control.summing_junction(["y", "-ym"], "e", dt=dt, name="e_sum"),
        control.summing_junction(["r", "-e"], "q_in", dt=dt, name="q_sum"),
    ]
    return control.interconnect(blocks, inplist=["r", "y"], outlist=["u"], inputs=["r", "y"], outputs=["u"], name="IMC")


def controller_system(controller) -> control.InterconnectedSystem:
    """The linear model of any of the position controllers."""
    for kind, build in ((EIMC, eimc_system), (PIV, piv_system), (ConventionalIMC, imc_system)):
        if isinstance(controller, kind):
            return build(controller)
    raise TypeError(f"no linear model for {type(controller).__name__}")


def current_loop_system(c: CurrentLoop) -> control.InterconnectedSystem:
    """V = K_p·(i* − I_m) + K_i·T/(z − 1)·(i* − I_m)."""
    dt = c.dt
    blocks = [
        control.summing_junction(["i_star", "-i_meas"], "ie", dt=dt, name="ie_sum"),
        _gain(c.design.kp_V_per_A, dt, "ie", "vp", "Kp_c"),
        integrator_system(c.integrator, "ie", "vi", "Ki_c"),
        control.summing_junction(["vp", "vi"], "V", dt=dt, name="V_sum"),
    ]
    return control.interconnect(blocks, inplist=["i_star", "i_meas"], outlist=["V"], inputs=["i_star", "i_meas"], outputs=["V"], name="current_loop")


def plant_system(A: np.ndarray, B: np.ndarray, dt: float) -> control.StateSpace:
    """The twin's linearisation (state Δx_b, Δẋ_b, ΔI; input ΔV), ZOH-sampled at ``dt``;
    outputs the gap ``y`` and the current ``i_meas``."""
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    cont = control.ss(A, B, C, np.zeros((2, 1)))
    return control.sample_system(cont, dt, "zoh", inputs=["V"], outputs=["y", "i_meas"], name="plant")


def plant_chain(current_loop: CurrentLoop, A: np.ndarray, B: np.ndarray,
                command_delay_samples: int = 0) -> control.InterconnectedSystem:
    """What a position controller drives: its current command ``u`` → z⁻ⁿ → current loop →
    plant → gap ``y`` (the "plant" G of eq. 10, current loop included)."""
    dt = current_loop.dt
    blocks = [
        delay_system(command_delay_samples, dt, "u", "i_star", "command_delay"),
        current_loop_system(current_loop),
        plant_system(A, B, dt),
    ]
    return control.interconnect(blocks, inplist=["u"], outlist=["y"], inputs=["u"], outputs=["y"], name="plant_chain")


def closed_loop(controller, current_loop: CurrentLoop, A: np.ndarray, B: np.ndarray,
                command_delay_samples: int = 0) -> control.InterconnectedSystem:
    """The whole loop: controller → (+ d) → z⁻ⁿ → current loop → plant.

    Inputs ``r`` (reference) and ``d`` (a current disturbance at the plant input, as in
    eq. 10, where G includes the delay); outputs ``y`` (gap) and ``u`` (the controller's
    command), in deviations.
    """
    dt = controller.dt
    chain = plant_chain(current_loop, A, B, command_delay_samples)
    blocks = [
        controller_system(controller),
        control.summing_junction(["u", "d"], "u_plant", dt=dt, name="d_sum"),
        control.interconnect([chain], inplist=["u"], outlist=["y"], inputs=["u_plant"], outputs=["y"], name="G"),
    ]
    return control.interconnect(blocks, inplist=["r", "d"], outlist=["y", "u"], inputs=["r", "d"], outputs=["y", "u"],
                                name="closed_loop")


def spectral_radius(system) -> float:
    """max |λ| over the eigenvalues of the interconnection's state matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(system.A)))))


def is_internally_stable(system) -> bool:
    """All eigenvalues of the interconnection's state matrix strictly inside the unit circle."""
    return spectral_radius(system) < 1.0
