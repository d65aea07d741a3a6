"""The interface every position controller offers, and the constants they share."""

from __future__ import annotations

import math
from typing import Protocol

#: The operating gap the paper's model, eq. (32), and Quanser's PIV design use [m].
DESIGN_GAP_M = 0.006

#: A run's set-point unless it names one, the centre of the servo pattern (Table 1's 9 mm) [mm]
#: (in mm, as a run states it: 9.0·1e-3 is the gap in metres every design then uses, to the bit).
SETPOINT_MM = 9.0

#: Quanser limits the commanded coil current to this range [A].
CURRENT_COMMAND_LIMITS_A = (0.0, 3.0)


class PlantConstants(Protocol):
    """The plant's constants a design reads (``twin.params.PlantParams`` is one), SI units.

    Read-only members, so a frozen dataclass (``PlantParams``) is one."""

    @property
    def travel_m(self) -> float: ...

    @property
    def gravity_m_s2(self) -> float: ...

    @property
    def inductance_H(self) -> float: ...

    @property
    def resistance_ohm(self) -> float: ...

    def equilibrium_current_A(self, gap_m: float) -> float: ...


class PositionController(Protocol):
    """A discrete position controller: gap reference and measurement in, current command out.

    ``dt`` is its fixed sample period [s].  ``step`` is called once per period with the time
    [s], the reference gap [m] and the measured gap [m]; it returns the coil-current command
    [A], which the loop holds for one period (and the current loop clamps to 0–3 A).
    ``reset`` returns it to its initial state.

    Optionally, ``linear_system()`` returns the law as a discrete LTI (python-control, sample
    time ``dt``) from inputs ``r`` and ``y`` to output ``u``, in deviations from the operating
    point, for the linear analysis (``docs/controllers.md``).
    """

    @property
    def dt(self) -> float:
        """The fixed sample period [s] (a plain attribute is one)."""
        ...

    def reset(self, initial_gap_m: float | None = None) -> None:
        """Return to the initial state; filters on the measurement start at rest at
        ``initial_gap_m`` when it is given (a bumpless start)."""

    def step(self, t_s: float, ref_m: float, gap_meas_m: float) -> float: ...


class MeasuringController(PositionController, Protocol):
    """A position controller that also reads what the rig measures besides the gap.

    It declares ``measures_current = True``, and every front end (a run, a batch, the
    identification, SIL, the Gymnasium policy) then calls

        step(t_s, ref_m, gap_meas_m, current_meas_A, voltage_V)

    with I_m[k], the coil current the current loop's ADC reads at t_k [A] (the sense
    resistor's, quantised: what the PI itself sees), and V[k − 1], the voltage the amplifier
    applied over the last period [V], or None where the front end does not know it (SIL's
    observation and the Gymnasium environment carry the current only).  A controller that does
    not declare it keeps the three-argument ``step``.
    """

    measures_current: bool

    def step(  # type: ignore[override]  # the measuring form: two readings more
        self, t_s: float, ref_m: float, gap_meas_m: float, current_meas_A: float, voltage_V: float | None
    ) -> float: ...


def measures_current(controller: object) -> bool:
    """Whether ``controller`` asks for the measured current and voltage at each step
    (``MeasuringController``: its ``measures_current`` is True)."""
    return getattr(controller, "measures_current", False) is True


class NoLinearModel(TypeError):
    """The controller offers no ``linear_system()``."""


def nearest_samples(theta_s: float, dt: float) -> int:
    """n = ⌊θ/T + ½⌋: a design's model delay θ as the nearest whole number of samples (halves
    round up).  Not the run's transport delay, which is the whole periods within it
    (``sim.fields.delay_samples``, ⌊τ/T⌋): a model rounds to what it matches best, a delay line
    holds whole samples only."""
    if not (math.isfinite(theta_s) and theta_s >= 0):
        raise ValueError(f"delay θ = {theta_s!r} s: must be ≥ 0 s")
    return int(math.floor(theta_s / dt + 0.5 + 1e-9))


def overshoot_damping(overshoot: float) -> float:
    """ζ = |ln PO|/√(π² + ln² PO), the damping ratio that gives a step overshoot PO."""
    if not (0 < overshoot < 1):
        raise ValueError(f"overshoot = {overshoot!r}: must be a fraction in (0, 1)")
    log = math.log(overshoot)
    return abs(log) / math.sqrt(math.pi**2 + log**2)
