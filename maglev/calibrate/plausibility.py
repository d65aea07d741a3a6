"""Before any fit: does each column hold what its name says, in its unit?  Limits from the twin.

Every limit is a fact of the plant, read from the model, the sensor and the amplifier:

    gap x_meas      T_b ± K_r·V_range (the ADC's reach) every sample; the bulk (0.1–99.9 %)
                    within [−SENSOR_TOLERANCE_M, T_b + SENSOR_TOLERANCE_M]; the median above
                    the force law's min_gap (a ball held at the magnet face is not a run)
    motion          the gap spans at least ``MIN_MOTION_COUNTS`` ADC counts
    current I_meas  ±V_range/R_s (the current sensor's reach) every sample; the bulk within
                    the command's 0–3 A widened by ``CURRENT_TOLERANCE`` of it
    voltage V       |V| ≤ the amplifier's rail (``voltage_limit_V``), within ``RAIL_TOLERANCE``
    sensor volts    ±V_range
    sample period T ≤ τ/``SAMPLES_PER_TIME_CONSTANT``, τ = 1/√(2g/T_b) the ball's unstable time
                    constant at its largest gap: a slower loop cannot levitate the ball

Between columns, the coil's law tells the current from the voltage and the command: the
measured current obeys I[k+1] = a·I[k] + b·V[k], a = e^(−R·T/L), b = (1 − a)/R, with R and L
a coil's (``coil_law``); a command, or the voltage, in the current's column does not.  A pair
of columns that obeys it only swapped is refused naming the swap and the ``--column`` options
that state it (``swap_refusal``), as is a measured gap smoother than the reference
(``reference_swap_refusal``: the sensor's noise is in the gap, not in a reference); so is a
``.mat`` whose rows are not in QUARC's order, with the order their values say (``recording``).

A column that fails is refused in one line (``recording`` raises it as a ``RecordingError``) naming the column, what it
holds and, when a power of 1000 would make it plausible, the likely unit mistake and the
``--column NAME=SOURCE*SCALE`` that states it ("gap_meas_mm holds 0.006–0.014 mm: metres under
a millimetre column?").  The checks see every sample once: milliseconds for an hour's run.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A
from maglev.sim.fields import nominal_params
from maglev.twin.sensor import SensorParams

#: A sensor's gain error and offset move the reading this far past the travel at most [m]
#: (a larger offset is not looked for on the post either: ``seeds.REST_RANGE_M``).
SENSOR_TOLERANCE_M = 2e-3
#: The bulk of the current may pass the command's limits by this fraction of the upper one.
CURRENT_TOLERANCE = 0.1
#: The amplifier's output may read this fraction beyond its rail (the ADC's own error).
RAIL_TOLERANCE = 0.02
#: A recording whose gap spans fewer ADC counts than this holds no motion.
MIN_MOTION_COUNTS = 4
#: A rig levitating the ball samples at least this often per unstable time constant.
SAMPLES_PER_TIME_CONSTANT = 4
#: The bulk of a column: these quantiles [%].
BULK_PERCENT = (0.1, 99.9)

#: The SI scales a column's unit may be confused with, by quantity: scale → (name, plural).
_UNITS = {
    "length": {1.0: "metres", 1e-3: "millimetres", 1e-6: "micrometres"},
    "current": {1.0: "amperes", 1e-3: "milliamperes"},
    "voltage": {1.0: "volts", 1e-3: "millivolts"},
    "time": {1.0: "seconds", 1e-3: "milliseconds", 1e-6: "microseconds"},
}
#: Our columns: (quantity, SI scale of the column's unit).
COLUMN_UNITS = {
    "time_s": ("time", 1.0),
    "gap_meas_mm": ("length", 1e-3),
    "gap_meas_m": ("length", 1.0),
    "sensor_V": ("voltage", 1.0),
    "current_A": ("current", 1.0),
    "voltage_V": ("voltage", 1.0),
    "ref_mm": ("length", 1e-3),
    "ref_m": ("length", 1.0),
    "current_cmd_A": ("current", 1.0),
}


def _span(values: np.ndarray) -> tuple[float, float]:
    low, high = np.percentile(values, BULK_PERCENT)
    return float(low), float(high)


def gap_problem(gap_m: np.ndarray) -> str | None:
    """What is implausible about a measured gap [m], or None."""
    params, sensor = nominal_params(), SensorParams()
    reach = sensor.readout_m_per_V * sensor.adc_range_V
    travel = params.travel_m
    if np.any(np.abs(gap_m - travel) > reach * (1 + 1e-9)):
        return f"beyond the sensor's reach, {(travel - reach) * 1e3:.3g}–{(travel + reach) * 1e3:.3g} mm"
    low, high = _span(gap_m)
    if low < -SENSOR_TOLERANCE_M or high > travel + SENSOR_TOLERANCE_M:
        return (
            f"outside the travel, 0–{travel * 1e3:g} mm ± {SENSOR_TOLERANCE_M * 1e3:g} mm for the sensor's "
            "gain and offset"
        )
    if float(np.median(gap_m)) < params.min_gap_m:
        return f"a ball held against the magnet (median below the force law's {params.min_gap_m * 1e3:g} mm)"
    if float(np.ptp(gap_m)) < MIN_MOTION_COUNTS * sensor.count_m:
        return (
            f"no motion: it spans less than {MIN_MOTION_COUNTS} ADC counts "
            f"({MIN_MOTION_COUNTS * sensor.count_m * 1e3:.3g} mm); is the ball levitating?"
        )
    return None


def current_problem(current_A: np.ndarray) -> str | None:
    """What is implausible about a measured coil current [A], or None."""
    sensor = SensorParams()
    reach = sensor.adc_range_V / nominal_params().sense_resistance_ohm
    if np.any(np.abs(current_A) > reach * (1 + 1e-9)):
        return f"beyond the current sensor's reach, ±{reach:g} A"
    low_limit, high_limit = CURRENT_COMMAND_LIMITS_A
    margin = CURRENT_TOLERANCE * high_limit
    low, high = _span(current_A)
    if low < low_limit - margin or high > high_limit + margin:
        return f"outside the coil's {low_limit:g}–{high_limit:g} A (± {margin:g} A)"
    return None


def voltage_problem(voltage_V: np.ndarray) -> str | None:
    """What is implausible about the amplifier's voltage [V], or None."""
    rail = nominal_params().voltage_limit_V
    if np.any(np.abs(voltage_V) > rail * (1 + RAIL_TOLERANCE)):
        return f"beyond the amplifier's ±{rail:g} V rail"
    return None


def sensor_volts_problem(volts: np.ndarray) -> str | None:
    """What is implausible about the position sensor's volts, or None."""
    reach = SensorParams().adc_range_V
    if np.any(np.abs(volts) > reach * (1 + 1e-9)):
        return f"beyond the ADC's ±{reach:g} V"
    return None


def longest_period_s() -> float:
    """τ/``SAMPLES_PER_TIME_CONSTANT``, τ = 1/√(2g/T_b): the longest period a levitating loop runs at."""
    params = nominal_params()
    return math.sqrt(params.travel_m / (2 * params.gravity_m_s2)) / SAMPLES_PER_TIME_CONSTANT


def period_problem(period_s: np.ndarray) -> str | None:
    """What is implausible about a sample period [s] (an array of one), or None."""
    longest = longest_period_s()
    if float(period_s[0]) > longest:
        return (
            f"a period beyond {longest * 1e3:.3g} ms ({1 / longest:.3g} Hz): a loop that slow cannot levitate "
            f"the ball (its unstable time constant is {longest * SAMPLES_PER_TIME_CONSTANT * 1e3:.3g} ms)"
        )
    return None


#: Our column → its check (on SI values).
CHECKS: dict[str, Callable[[np.ndarray], str | None]] = {
    "gap_meas_mm": gap_problem,
    "gap_meas_m": gap_problem,
    "sensor_V": sensor_volts_problem,
    "current_A": current_problem,
    "voltage_V": voltage_problem,
}


#: The coil's law must explain at least this fraction of the current's sample-to-sample change ...
COIL_LAW_R2 = 0.5
#: ... with a resistance R = R_c + R_s and an inductance within this factor of the model's.
COIL_LAW_FACTOR = 10.0


def coil_law(current_A: np.ndarray, voltage_V: np.ndarray, period_s: float) -> tuple[float, float, float]:
    """(R [Ω], L [H], r²) of I[k+1] = a·I[k] + b·V[k] fitted by least squares, R = (1 − a)/b,
    L = −R·T/ln a, r² the fraction of Σ(I[k+1] − I[k])² it explains (NaN where a, b are no coil's)."""
    design = np.column_stack([current_A[:-1], voltage_V[:-1]])
    (a, b), *_ = np.linalg.lstsq(design, current_A[1:], rcond=None)
    change = float(np.sum(np.square(np.diff(current_A))))
    r2 = 1 - float(np.sum(np.square(current_A[1:] - design @ (a, b)))) / change if change > 0 else math.nan
    if not (0 < a < 1 and b > 0):
        return math.nan, math.nan, r2
    resistance = (1 - a) / b
    return resistance, -resistance * period_s / math.log(a), r2


def obeys_coil_law(current_A: np.ndarray, voltage_V: np.ndarray, period_s: float) -> bool:
    """The pair behaves as a coil's current and voltage: R and L within ``COIL_LAW_FACTOR`` of
    the model's, r² ≥ ``COIL_LAW_R2``."""
    params = nominal_params()
    resistance, inductance, r2 = coil_law(current_A, voltage_V, period_s)
    within = [
        params.resistance_ohm / COIL_LAW_FACTOR <= resistance <= params.resistance_ohm * COIL_LAW_FACTOR,
        params.inductance_H / COIL_LAW_FACTOR <= inductance <= params.inductance_H * COIL_LAW_FACTOR,
    ]
    return all(within) and r2 >= COIL_LAW_R2


def swap_refusal(columns: dict[str, np.ndarray], sources: dict[str, str], period_s: float) -> str | None:
    """The one-line refusal of a current, voltage and command that obey the coil's law only
    swapped (None if the recorded pair obeys it, or no swap does)."""
    if "current_A" not in columns or "voltage_V" not in columns:
        return None
    if obeys_coil_law(columns["current_A"], columns["voltage_V"], period_s):
        return None
    roles = [name for name in ("current_A", "voltage_V", "current_cmd_A") if name in columns]
    for current in roles:
        for voltage in roles:
            if current == voltage or (current, voltage) == ("current_A", "voltage_V"):
                continue
            if obeys_coil_law(columns[current], columns[voltage], period_s):
                said = {"current_A": current, "voltage_V": voltage}
                if "current_cmd_A" in columns:
                    said["current_cmd_A"] = next(r for r in roles if r not in (current, voltage))
                options = " ".join(f"--column {ours}={sources[other]}" for ours, other in said.items() if ours != other)
                return (
                    f"{sources['current_A']} (current_A) and {sources['voltage_V']} (voltage_V) do not behave as a "
                    f"coil's current and voltage (I[k+1] = a·I[k] + b·V[k] explains too little), but "
                    f"{sources[current]} and {sources[voltage]} do: the columns look swapped (say so: {options})"
                )
    return None


#: A reference this many times rougher than the measured gap is the measured gap (median |Δ²|).
ROUGHER = 10.0


def roughness_m(values_m: np.ndarray) -> float:
    """The median |second difference| of a gap-like column [m]: a sensor's noise and ADC steps
    in a measured gap, nearly zero in a reference between its corners."""
    return float(np.median(np.abs(np.diff(values_m, 2)))) if values_m.size >= 3 else 0.0


def reads_as_the_gap(ref_m: np.ndarray, gap_m: np.ndarray) -> bool:
    """Whether the "reference" is the measured gap: ``ROUGHER`` times rougher than the "gap",
    and as rough as a sensor (half an ADC count or more: a flat, a noise-free or a finely
    quantised gap is not taken for a reference)."""
    rough_ref = roughness_m(ref_m)
    return rough_ref > ROUGHER * roughness_m(gap_m) and rough_ref >= SensorParams().count_m / 2


def reference_swap_refusal(columns: dict[str, np.ndarray], sources: dict[str, str]) -> str | None:
    """The one-line refusal of a measured gap and a reference that look swapped (``reads_as_the_gap``;
    None if not).  ``columns`` in SI units."""
    gap = next((name for name in ("gap_meas_mm", "gap_meas_m") if name in columns), None)
    ref = next((name for name in ("ref_mm", "ref_m") if name in columns), None)
    if gap is None or ref is None or not reads_as_the_gap(columns[ref], columns[gap]):
        return None
    return (
        f"{sources[gap]} ({gap}) is smoother than {sources[ref]} ({ref}): median |second difference| "
        f"{roughness_m(columns[gap]) * 1e6:.3g} µm against {roughness_m(columns[ref]) * 1e6:.3g} µm, where a "
        f"measured gap carries the sensor's noise and a reference does not: the columns look swapped (say so: "
        f"--column {gap}={sources[ref]} --column {ref}={sources[gap]})"
    )


def _held(values: np.ndarray, unit: str) -> str:
    low, high = float(np.min(values)), float(np.max(values))
    if low == high:
        return f"{low:.4g} {unit} throughout"
    return f"{low:.4g}–{high:.4g} {unit}"


def unit_hint(column: str, values_si: np.ndarray, check: Callable[[np.ndarray], str | None], source: str) -> str:
    """'metres under a millimetre column? (--column C=SRC*1000)' if a power of 1000 cures it."""
    quantity, unit_scale = COLUMN_UNITS[column]
    units = _UNITS[quantity]
    for factor in (1e3, 1e-3, 1e6, 1e-6):
        if check(values_si * factor) is None:
            actual = unit_scale * factor
            name = next((n for s, n in units.items() if math.isclose(s, actual)), None)
            said = units.get(unit_scale, "")
            if name is None:
                continue
            article = "an" if said[:1] in "aeiou" else "a"
            return f"{name} under {article} {said[:-1]} column? (say so: --column {column}={source}*{factor:g})"
    return ""


def column_refusal(column: str, values_si: np.ndarray, label: str, source: str, shown: np.ndarray) -> str | None:
    """The one-line refusal of ``column`` if its check fails (None if it passes); ``shown`` are
    its values as the file holds them."""
    check = CHECKS.get(column)
    problem = None if check is None else check(values_si)
    if check is None or problem is None:
        return None
    unit = column.rsplit("_", 1)[-1]
    hint = unit_hint(column, values_si, check, source)
    return f"{label} ({column}) holds {_held(shown, unit)}: {problem}" + (f"; {hint}" if hint else "")


def period_refusal(period_s: float, source: str) -> str | None:
    """The one-line refusal of a sample period no rig levitates at (None if it is one)."""
    values = np.array([period_s])
    problem = period_problem(values)
    if problem is None:
        return None
    hint = unit_hint("time_s", values, period_problem, source)
    return f"time_s steps by {period_s:.6g} s ({1 / period_s:.4g} Hz): {problem}" + (f"; {hint}" if hint else "")
