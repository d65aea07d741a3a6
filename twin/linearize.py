"""Linearise the twin itself about a levitating equilibrium, with ``mujoco.mjd_transitionFD``.

MuJoCo returns the discrete transition x[k+1] = A_d·x[k] + B_d·u[k] for one physics step h,
state x = (Δx_b, Δẋ_b, ΔI), input u = ΔV.  Semi-implicit Euler's one-step map matches the
exponential of the continuous dynamics only to O(h), and mjd_transitionFD does not take the
model's RK4, so the transition is taken on a copy of the model (same plugin, same forces)
with semi-implicit Euler and a step of ``LINEARIZATION_STEP_S``, where those artefacts fall
below 1e-4.  The
continuous model follows from the matrix logarithm of the augmented transition:

    logm([[A_d, B_d], [0, 1]])/h = [[A, B], [0, 0]]

The ball's current→gap transfer function is then read off A, to compare with eq. (31):
Δx_b/ΔI = −K_b·ω_b²/(s² − ω_b²).

Every rung of the plant's ladder (``twin.quantities``) linearises the same way: its terms are
in the plugin, so ``mjd_transitionFD`` sees them.  With the eddy lag the state has a fourth
component, the lag's deficit e = I_f − I; the current→gap transfer is read in (x_b, ẋ_b, I_f),
where τ_e·dI_f/dt = I − I_f, and is −K_b·ω_b²/((s² − ω_b²)(τ_e·s + 1)).  ``analytic`` gives the
ladder's own formulas: ω_b = √(n·g/x_e), K_b = 2·x_e/(n·I_c0·(1 + β·I_c0²)), the coil's pole
−(R_c + R_s)/L(x_b0).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from maglev.twin.contact import CONTACT_BIT
from maglev.twin.params import LADDER_DEFAULTS
from maglev.twin.plant import Plant

#: physics step of the model copy that mjd_transitionFD differentiates [s]
LINEARIZATION_STEP_S = 2e-6


@dataclass(frozen=True)
class Linearization:
    """The twin's linear model at one gap (SI units; state Δx_b [m], Δẋ_b [m/s], ΔI [A])."""

    gap_m: float
    equilibrium_current_A: float
    A: np.ndarray  # continuous-time state matrix
    B: np.ndarray  # input: coil voltage [V]
    ball_poles_rad_s: tuple[float, float]
    coil_pole_rad_s: float
    current_to_gap_num: np.ndarray  # Δx_b/ΔI, coefficients in s, highest first
    current_to_gap_den: np.ndarray

    @property
    def gain_m_per_A(self) -> float:
        """|Δx_b/ΔI| at s = 0: the K_b of eq. (31) (the sign of eq. 32's K is negative)."""
        return float(self.current_to_gap_num[-1] / self.current_to_gap_den[-1])


def equilibrium_current_A(plant: Plant, gap_m: float) -> float:
    """The current at which the twin's ball has zero acceleration at ``gap_m`` (root of qacc)."""
    data = plant.data

    def qacc(current_A: float) -> float:
        plant.reset_levitating(gap_m)
        data.act[plant.current_index] = current_A
        data.ctrl[plant.actuator_index] = plant.params.resistance_ohm * current_A
        mujoco.mj_forward(plant.model, data)
        return float(data.qacc[plant.velocity_index])

    guess = plant.params.equilibrium_current_A(gap_m)
    return float(scipy.optimize.brentq(qacc, 0.5 * guess, 2.0 * guess, xtol=1e-14, rtol=1e-14))


def linearize(plant: Plant, gap_m: float, eps: float = 1e-7, timestep_s: float = LINEARIZATION_STEP_S) -> Linearization:
    """Linearise ``plant`` at the equilibrium for ``gap_m`` (the plant is left levitating there)."""
    current = equilibrium_current_A(plant, gap_m)
    model = copy.copy(plant.model)
    model.opt.timestep = timestep_s
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    model.opt.disableflags |= CONTACT_BIT  # the levitating ball's dynamics: no contact in the differences
    data = mujoco.MjData(model)
    data.qpos[plant.gap_index] = gap_m
    data.act[plant.current_index] = current
    data.ctrl[plant.actuator_index] = plant.params.resistance_ohm * current
    mujoco.mj_forward(model, data)

    nx = 2 * model.nv + model.na
    A_d = np.zeros((nx, nx))
    B_d = np.zeros((nx, model.nu))
    mujoco.mjd_transitionFD(model, data, eps, True, A_d, B_d, None, None)

    h = model.opt.timestep
    augmented = np.zeros((nx + model.nu, nx + model.nu))
    augmented[:nx, :nx] = A_d
    augmented[:nx, nx:] = B_d
    augmented[nx:, nx:] = np.eye(model.nu)
    log = np.real(scipy.linalg.logm(augmented)) / h
    A, B = log[:nx, :nx], log[:nx, nx:]

    # the ball's two states, driven by the current (the coupling column of A); with the eddy lag,
    # the lagged current I_f = I + e too (the state moved to (x_b, ẋ_b, I, I_f))
    ball = slice(0, 2)
    if nx == 3:
        num, den = scipy.signal.ss2tf(A[ball, ball], A[ball, 2:3], np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    else:
        to_lagged = np.eye(nx)
        to_lagged[3, 2] = 1.0  # I_f = I + e
        lagged = to_lagged @ A @ np.linalg.inv(to_lagged)
        driven = [0, 1, 3]
        num, den = scipy.signal.ss2tf(
            lagged[np.ix_(driven, driven)], lagged[driven, 2:3], np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1))
        )
    poles = np.sort(np.real(np.linalg.eigvals(A[ball, ball])))
    return Linearization(
        gap_m=gap_m,
        equilibrium_current_A=current,
        A=A,
        B=B,
        ball_poles_rad_s=(float(poles[0]), float(poles[1])),
        coil_pole_rad_s=float(np.real(A[2, 2])),
        current_to_gap_num=np.trim_zeros(num[0], "f") if np.any(num[0]) else num[0],
        current_to_gap_den=den,
    )


def analytic(plant: Plant, gap_m: float) -> dict:
    """The same quantities from eq. (31)/(32)'s formulas, for comparison."""
    p = plant.params
    omega = p.ball_pole_rad_s(gap_m)
    coil_pole = -1 / p.coil_time_constant_s if p.inductance_gap_H == 0 else -p.resistance_ohm / p.inductance_at_H(gap_m)
    return {
        "gap_mm": gap_m * 1e3,
        "equilibrium_current_A": p.equilibrium_current_A(gap_m),
        "ball_poles_rad_s": [-omega, omega],
        "coil_pole_rad_s": coil_pole,
        "gain_m_per_A": p.gain_at_m_per_A(gap_m),
        "time_constant_s": 1 / omega,
    }


def ladder_terms(params) -> dict[str, float]:
    """The ladder's terms that are on in ``params`` (PlantParams' fields, SI): {} for the ideal plant."""
    return {name: getattr(params, name) for name, off in LADDER_DEFAULTS.items() if getattr(params, name) != off}


def _relative_error(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


def comparison(plant: Plant, gap_m: float) -> dict:
    """The twin's linearisation at ``gap_m`` beside eq. (31)/(32)'s formulas, JSON-ready (SI)."""
    lin = linearize(plant, gap_m)
    ref = analytic(plant, gap_m)
    return {
        "gap_mm": gap_m * 1e3,
        "ladder": ladder_terms(plant.params),
        "equilibrium_current_A": lin.equilibrium_current_A,
        "ball_poles_rad_s": list(lin.ball_poles_rad_s),
        "coil_pole_rad_s": lin.coil_pole_rad_s,
        "gain_m_per_A": lin.gain_m_per_A,
        "time_constant_s": 1 / lin.ball_poles_rad_s[1],
        "current_to_gap_tf": {"num": lin.current_to_gap_num.tolist(), "den": lin.current_to_gap_den.tolist()},
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "state": ["gap_m", "velocity_m_s", "current_A"],
        "input": "voltage_V",
        "analytic": ref,
        "relative_error": {
            "equilibrium_current_A": _relative_error(lin.equilibrium_current_A, ref["equilibrium_current_A"]),
            "ball_pole_rad_s": _relative_error(lin.ball_poles_rad_s[1], ref["ball_poles_rad_s"][1]),
            "coil_pole_rad_s": _relative_error(lin.coil_pole_rad_s, ref["coil_pole_rad_s"]),
            "gain_m_per_A": _relative_error(lin.gain_m_per_A, ref["gain_m_per_A"]),
        },
    }


def format_comparison(result: dict) -> str:
    """``comparison``'s result as the text ``maglev linearize`` prints."""
    err, ref = result["relative_error"], result["analytic"]
    A, B = np.array(result["A"]), np.array(result["B"])
    with np.printoptions(precision=6, suppress=False):
        ladder = result.get("ladder") or {}
        rung = ", ".join(f"{name} = {value:g}" for name, value in ladder.items()) or "the ideal plant"
        state = "Δx_b [m], Δẋ_b [m/s], ΔI [A]" + (", Δe [A] (the eddy lag's I_f − I)" if len(result["A"]) == 4 else "")
        lines = [
            f"Twin linearised at x_b0 = {result['gap_mm']:g} mm (mjd_transitionFD, continuous time); rung: {rung}",
            f"state ({state}), input ΔV [V]",
            f"A =\n{A}\nB =\n{B}",
            f"{'quantity':<28}{'twin':>16}{'eq. (31)/(32)':>16}{'rel. error':>12}",
        ]
    rows = [
        (
            "equilibrium current [A]",
            result["equilibrium_current_A"],
            ref["equilibrium_current_A"],
            err["equilibrium_current_A"],
        ),
        ("ball poles ±ω_b [rad/s]", result["ball_poles_rad_s"][1], ref["ball_poles_rad_s"][1], err["ball_pole_rad_s"]),
        ("coil pole [rad/s]", result["coil_pole_rad_s"], ref["coil_pole_rad_s"], err["coil_pole_rad_s"]),
        ("gain K_b [m/A]", result["gain_m_per_A"], ref["gain_m_per_A"], err["gain_m_per_A"]),
        ("time constant τ [s]", result["time_constant_s"], ref["time_constant_s"], err["ball_pole_rad_s"]),
    ]
    lines += [f"{name:<28}{twin:>16.6g}{formula:>16.6g}{rel:>12.2e}" for name, twin, formula, rel in rows]
    num, den = np.array(result["current_to_gap_tf"]["num"]), np.array(result["current_to_gap_tf"]["den"])
    omega = ref["ball_poles_rad_s"][1]
    lines.append(f"Δx_b/ΔI (twin)     = ({np.array2string(num, precision=5)}) / ({np.array2string(den, precision=5)})")
    lines.append(f"Δx_b/ΔI (eq. 31)   = −{ref['gain_m_per_A'] * omega**2:.5g} / (s² − {omega**2:.5g})")
    return "\n".join(lines)
