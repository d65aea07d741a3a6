"""What every controller is designed on: :class:`DesignPlant`, the plant as its designer knows it.

Every controller, built-in or a user's, is designed on a :class:`DesignPlant`: the nominal
twin (``models/maglev.xml`` as it stands) at the run's control rate, with the run's known
command delay.  A run whose plant constants differ from the model's is therefore a model
mismatch, as on a real rig.  (``sim.build`` designs a run's controller on it; the registry's
factories take it.)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypedDict

import mujoco
import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A, SETPOINT_MM
from maglev.controllers.current import CurrentLoop, design_current_loop
from maglev.sim.fields import delay_samples, nominal_params
from maglev.twin.model import load_model
from maglev.twin.params import PlantParams
from maglev.twin.plant import Plant

if TYPE_CHECKING:  # imported where they are used, so that importing this module stays light
    import control

    from maglev.sim.linear import ChainLimits
    from maglev.twin.linearize import Linearization


class ChainDescription(TypedDict):
    """``DesignPlant.describe_chain``'s result (``maglev linearize --chain --json``)."""

    gap_mm: float
    rate_hz: float
    dt_s: float
    equilibrium_current_A: float
    input: str
    output: str
    states: list[str]
    outputs: list[str]
    limits: ChainLimitsDescription
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]]
    poles_z: list[list[float]]
    dc_gain_m_per_A: float


class ChainLimitsDescription(TypedDict):
    """``sim.linear.ChainLimits`` as JSON (absolute values, and the operating point)."""

    current_command_A: list[float]
    voltage_V: list[float]
    operating_current_A: float
    operating_voltage_V: float


def read_only(*arrays: np.ndarray) -> None:
    """Freeze what a design hands a factory: a result shared by every later design in the process
    (cached) that a user's code edited in place would change them all, silently."""
    for array in arrays:
        array.setflags(write=False)


@functools.lru_cache(maxsize=32)
def _nominal_linearization(gap_m: float) -> Linearization:
    # the nominal model's linearisation is the same for every run: compute it once
    from maglev.twin.linearize import linearize

    return _frozen(linearize(Plant(model=load_model()), gap_m))


def _frozen(lin: Linearization) -> Linearization:
    read_only(lin.A, lin.B, lin.current_to_gap_num, lin.current_to_gap_den)
    return lin


@dataclass(frozen=True)
class DesignPlant:
    """The plant as a controller's designer knows it (SI units).

    Attributes
    ----------
    params : the plant's constants, read from the model.
    dt : the control period T [s]; the controller must step at it.
    command_delay_s : the transport delay the run adds to the current command [s], known to
        the design (the EIMC's "model delay updated").
    model : the model designed on; None is the nominal ``models/maglev.xml``.
    setpoint_m : the set-point the run holds, the centre of its reference [m] (a run's
        ``setpoint_mm``): where a design for the operating point linearises (LQR's and the
        MPC's by default).
    """

    params: PlantParams
    dt: float
    command_delay_s: float = 0.0
    model: mujoco.MjModel | None = None
    setpoint_m: float = SETPOINT_MM * 1e-3

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.dt

    @property
    def command_delay_samples(self) -> int:
        return delay_samples(self.command_delay_s, self.dt)

    def equilibrium_current_A(self, gap_m: float) -> float:
        """I_c0 = x_b0·√(2·M_b·g/K_m), the current that holds the ball at ``gap_m``."""
        return self.params.equilibrium_current_A(gap_m)

    def linearization(self, gap_m: float) -> Linearization:
        """The twin linearised at ``gap_m`` (a ``twin.linearize.Linearization``, by
        ``mjd_transitionFD``; cached for the nominal model).  Its arrays are read-only: copy
        one to change it (``lin.A.copy()``)."""
        if self.model is None:
            return _nominal_linearization(gap_m)
        from maglev.twin.linearize import linearize

        return _frozen(linearize(Plant(model=self.model), gap_m))

    def current_loop(self) -> CurrentLoop:
        """Quanser's PI current loop at this rate (1.5 % overshoot, 15 ms peak time)."""
        return CurrentLoop(design_current_loop(self.params), self.dt, self.params.voltage_limit_V)

    def chain(
        self, gap_m: float, include_delay: bool = True, outputs: tuple[str, ...] = ("gap_m",)
    ) -> control.StateSpace:
        """What a position controller drives, as a discrete python-control state space at ``dt``
        with named states (``sim.linear.plant_chain``): current command u [A] → (z⁻ⁿ, the command
        delay) → current loop → amplifier → ZOH-sampled twin linearised at ``gap_m``, in
        deviations; ``outputs`` any of ``sim.linear.CHAIN_OUTPUTS`` (the gap, the coil current,
        the amplifier's voltage, the PI's integral), default the gap alone (cached for the
        nominal model; its A, B, C, D read-only).  ``chain_limits`` gives its rails."""
        if self.model is None:
            return _nominal_chain(self, gap_m, include_delay, tuple(outputs))
        return _chain(self, gap_m, include_delay, tuple(outputs))

    def chain_limits(self, gap_m: float) -> ChainLimits:
        """The chain's limits at ``gap_m``: Quanser's 0–3 A on the command and the amplifier's
        ±V rail, with the operating point (I_c0, V_0 = (R_c + R_s)·I_c0) its deviations start from."""
        from maglev.sim.linear import ChainLimits

        current = self.linearization(gap_m).equilibrium_current_A
        rail = self.params.voltage_limit_V
        return ChainLimits(
            current_command_A=CURRENT_COMMAND_LIMITS_A,
            voltage_V=(-rail, rail),
            operating_gap_m=gap_m,
            operating_current_A=current,
            operating_voltage_V=self.params.resistance_ohm * current,
        )

    def describe_chain(self, gap_m: float) -> ChainDescription:
        """``chain(gap_m)`` as JSON, every output: its named states and outputs, matrices, poles,
        static gain and limits (``maglev linearize --chain``)."""
        from maglev.sim.linear import CHAIN_OUTPUTS

        system = self.chain(gap_m, outputs=CHAIN_OUTPUTS)
        poles = np.linalg.eigvals(np.asarray(system.A))
        limits = self.chain_limits(gap_m)
        return {
            "gap_mm": gap_m * 1e3,
            "rate_hz": self.rate_hz,
            "dt_s": self.dt,
            "equilibrium_current_A": self.equilibrium_current_A(gap_m),
            "input": "current_cmd_A (deviation from the equilibrium current)",
            "output": "gap_m, current_A, voltage_V, pi_integral_V (deviations; the rows of C and D)",
            "states": list(system.state_labels),
            "outputs": list(system.output_labels),
            "limits": {
                "current_command_A": list(limits.current_command_A),
                "voltage_V": list(limits.voltage_V),
                "operating_current_A": limits.operating_current_A,
                "operating_voltage_V": limits.operating_voltage_V,
            },
            "A": np.asarray(system.A).tolist(),
            "B": np.asarray(system.B).tolist(),
            "C": np.asarray(system.C).tolist(),
            "D": np.asarray(system.D).tolist(),
            "poles_z": [[float(p.real), float(p.imag)] for p in poles],
            "dc_gain_m_per_A": float(np.real(np.asarray(system.dcgain()).reshape(-1)[0])),
        }


def _chain(plant: DesignPlant, gap_m: float, include_delay: bool, outputs: tuple[str, ...]) -> control.StateSpace:
    from maglev.sim.linear import plant_chain

    lin = plant.linearization(gap_m)
    delay = plant.command_delay_samples if include_delay else 0
    system = plant_chain(plant.current_loop(), lin.A, lin.B, delay, outputs)
    read_only(system.A, system.B, system.C, system.D)
    return system


_nominal_chain = functools.lru_cache(maxsize=64)(_chain)


@functools.lru_cache(maxsize=16)
def design_plant(
    rate_hz: float = 1000.0, command_delay_s: float = 0.0, setpoint_m: float = SETPOINT_MM * 1e-3
) -> DesignPlant:
    """The nominal twin at ``rate_hz``: what every controller is designed on."""
    return DesignPlant(nominal_params(), 1.0 / rate_hz, command_delay_s, setpoint_m=setpoint_m)


def format_chain(result: ChainDescription) -> str:
    """``describe_chain``'s result as the text ``maglev linearize --chain`` prints."""
    rate = result["rate_hz"]
    unstable = [complex(*p) for p in result["poles_z"] if abs(complex(*p)) > 1]
    rates = ", ".join(f"z = {p.real:.6f} ({np.log(p.real) * rate:.2f} rad/s)" for p in unstable)
    limits = result["limits"]
    (low_A, high_A), rail = limits["current_command_A"], limits["voltage_V"][1]
    return "\n".join(
        [
            f"Current command → gap at {rate:g} Hz (T = {result['dt_s'] * 1e3:g} ms), linearised at "
            f"{result['gap_mm']:g} mm (I_c0 = {result['equilibrium_current_A']:.5f} A): current loop, amplifier, ZOH",
            f"  {len(result['poles_z'])} states; unstable pole(s) {rates}",
            f"  static gain {result['dc_gain_m_per_A'] * 1e3:.4f} mm/A",
            f"  states {', '.join(result['states'])}",
            f"  outputs {', '.join(result['outputs'])}",
            f"  limits: command {low_A:g}–{high_A:g} A, voltage ±{rail:g} V (operating voltage "
            f"{limits['operating_voltage_V']:.3f} V)",
            "  (--json for A, B, C, D)",
        ]
    )
