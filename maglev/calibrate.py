"""Calibrate the twin to a rig: fit the plant's constants from a recorded run (issue #14).

The model fitted is the twin itself: ``models/maglev.xml`` with its electromagnet plugin,
compiled by ``twin.load_model(**constants)`` and stepped by MuJoCo (``mujoco.rollout``), with
the position sensor's gain and offset applied to the simulated gap as ``twin.sensor`` states:

    L_c·dI/dt = V − (R_c + R_s)·I,   M·ẍ_b = M·g − K_m·I²/(2·x_b²)            (the plugin)
    x̂_meas   = T_b − (K_r/K_s)·(T_b − x_b − x_o)                            (the sensor)

V is the recorded amplifier voltage, held over each sample; K_s the sensor's gain, x_o its
offset, K_r = 2.83 mm/V the gain the rig's software reads it with; R_s = 1 Ω, the sense
resistor, is held (only R_c + R_s enters the coil, and R_s also scales the current reading).

Method: multiple shooting.  The plant is open-loop unstable (the ball's pole is at
√(2g/x_b) ≈ 47 rad/s at 9 mm), so the recorded voltage replayed into one free simulation
leaves the recording within tens of milliseconds.  Replaying the recorded controller in
closed loop instead would need the position controller, which a recording does not identify
(only its output, the current command), and would fit the controller's errors into the plant.
Multiple shooting needs neither: the recording is cut into windows of ``window_s`` (60 ms,
about three unstable time constants: long enough for the constants to shape each window's
motion, short enough for the ball to stay near its recorded path from the seeds); each window
starts from its own initial state s_w = (x_b, ẋ_b, I), estimated with the constants, since a
rig records neither the velocity nor a noise-free gap or current.  All windows run as one
``mujoco.rollout`` batch.  The residual, whitened per channel,

    r = [(x̂_meas − x_meas)/σ_x (airborne windows) ; (Î − I_meas)/σ_I (all windows) ;
         (x̂_meas(T_b) − x_meas)/σ_x (samples with the ball resting on the post)]

is minimised over the constants θ by ``scipy.optimize.least_squares`` (trust-region
reflective) with the initial states projected out (variable projection, Golub–Pereyra): every
evaluation re-solves each window's s_w for the θ given, by Gauss–Newton on its three unknowns,
all windows in one batch; the Jacobian is Kaufman's, (I − Q_w·Q_wᵀ)·∂r/∂θ window by window,
Q_w a basis of ∂r/∂s_w.  The constants' columns come from forward differences through the twin
(one rollout per plugin constant), analytic for the sensor's two; the states' columns from one
perturbed rollout per state component, for all windows at once.  σ_x and σ_I are set to the
residuals' RMS per channel and the fit repeated.  Seeds: R_c and L_c by a linear regression
of the coil's exact discretisation, K_m by the mean force balance, the sensor as Quanser's.

Which data enter: a window is airborne when its measured gap stays ``POST_MARGIN_M`` below the
largest of the recording and above the magnet; the others give their current only (the coil
does not see the ball).  Samples with the ball resting on the post (``resting_samples``: at
the start, before lift-off, and after the ball is put down) are at the twin's rest gap, T_b
plus the contact's 2 µm sink, and pin the sensor's reading there.  They are used wherever
they are in the recording; they carry no motion, so the held-out score below is unaffected.

Uncertainty: covariance = s²·(JᵀJ)⁻¹ at the optimum, s² = ‖r‖²/(N − n), n counting the
initial states too; the constants' block is s²·S⁻¹, S = J_θᵀ(I − P_s)J_θ the Schur complement
of the states' block of JᵀJ.  95 % intervals: Student's t with N − n degrees of freedom, by the
delta method for θ = ln c.  They assume white residuals and the model's structure.

Identifiability: K_m and M enter the motion only as K_m/M (the acceleration is
g − (K_m/M)·I²/(2x_b²); the equilibrium current x_b·√(2·M·g/K_m) is the same ratio), so one of
them must be held: the default fits K_m with M at the model's value (a user weighs the ball:
``fixed={"mass_kg": …}``).  ``calibrate`` shows it: with both free, the correlation of their
estimates, from the Jacobian at the optimum, is +1 (scaling both changes nothing).  The
sensor's offset is pinned by the ball resting on the post (x_b = T_b); its gain and K_m/M by
the motion: across the gaps flown, the equilibrium current x_b·√(2Mg/K_m) and the current's
pull on the ball, 2g/I per ampere, separate them, with the correlation the report shows.  A
recording without the ball on the post leaves gain, offset and K_m nearly confounded
(|correlations| of 0.996 to 1 on the servo pattern): record from the post, or hold the offset.

Transport delay: the delay sits between the position controller's current command and the
PI current loop, ahead of the recorded voltage, so the plant (driven by V) does not see it:
it is identified from the controller side, where ``current_cmd_A`` is recorded, and is
independent of the plant's constants by construction.  The PI law of ``controllers.current``
in velocity form holds for every sample inside the rail:

    V[k] − V[k−1] = K_p·(e[k] − e[k−1]) + K_i·T·e[k−1],   e[k] = clip(I_cmd[k − n], 0, 3 A) − I_meas[k]

For each whole delay n from 0 to ``MAX_DELAY_S``, (K_p, K_i) are fitted by linear least squares
trimmed of samples where the law does not hold (the amplifier switched off, a lost sample);
the delay is the n with the smallest residual.  Its resolution is one sample (the twin's delay
is whole samples); the report gives the residual's ratio at the next best n, and K_p, K_i
against the nominal design, a check of the structure.

Validation: the last ``holdout_fraction`` of the recording is not fitted.  It is cut into
windows; each window's state is estimated from its first ``ESTIMATE_S`` (20 ms) with the
calibrated constants, and the rest of the window is predicted.  The score is
NRMSE = ‖y − ŷ‖/‖y − ȳ‖ per channel over the predicted samples (0 is perfect; MATLAB's
``compare`` reports 100·(1 − NRMSE) %), for the calibrated and for the nominal constants.

``mujoco.sysid`` is not used: its residual builds every perturbed model's rollouts on MjData
made from the first model, and the electromagnet plugin caches its constants in MjData, so
the Jacobian columns of K_m, R_c and L_c would be zero; it also needs extras the project does
not install (colorama, tabulate) and has no per-window initial states.  ``TwinBatch`` makes
MjData per model.
"""

from __future__ import annotations

import csv
import datetime
import functools
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
import scipy.io
import scipy.ndimage
import scipy.optimize
import scipy.stats

from controllers.base import CURRENT_COMMAND_LIMITS_A
from controllers.current import design_current_loop
from maglev.outputs import save_figure_atomic, write_json_atomic, write_text_atomic
from sim.errors import ConfigError
from sim.fields import nominal_params, physics_step_s
from sim.runner import finite_or_none
from twin.model import load_model
from twin.params import GAP_JOINT, COIL_ACTUATOR
from twin.plant import steps_per_period
from twin.sensor import SensorParams

# ---- what can be fitted ------------------------------------------------------------------------

#: Every constant ``calibrate`` can fit: its unit (the name carries it too) and what it is.
#: The names are those of ``calibrated.toml`` and of the run configuration.
QUANTITIES = {
    "km": ("N·m²/A²", "force constant K_m"),
    "coil_resistance_ohm": ("Ω", "coil resistance R_c"),
    "inductance_H": ("H", "coil inductance L_c"),
    "mass_kg": ("kg", "ball mass M_b"),
    "sensor_gain_mm_per_V": ("mm/V", "position sensor's gain K_s"),
    "sensor_offset_mm": ("mm", "position sensor's offset x_o"),
    "delay_ms": ("ms", "transport delay on the current command"),
}
#: Constants of the plugin and the ball: written into the model by ``twin.load_model``.
PLANT_NAMES = ("km", "coil_resistance_ohm", "inductance_H", "mass_kg")
#: Constants of the sensor: applied to the simulated gap.
SENSOR_NAMES = ("sensor_gain_mm_per_V", "sensor_offset_mm")
#: The default fit: everything but the ball's mass (K_m/M is all the motion sees).
DEFAULT_FIT = ("km", "coil_resistance_ohm", "inductance_H", "sensor_gain_mm_per_V", "sensor_offset_mm",
               "delay_ms")

#: The shooting windows' length [s].
DEFAULT_WINDOW_S = 0.06
#: Held-out windows: the initial state is estimated from this much of each [s].
ESTIMATE_S = 0.02
#: Delays searched: 0 to this [s].
MAX_DELAY_S = 0.05
#: A window is used for the motion only if its gap stays this far below the largest [m].
POST_MARGIN_M = 0.3e-3
#: The shortest recording calibrate accepts [s] (fit and held-out part together).
MIN_DURATION_S = 2.0
#: Tolerance on the sample period: every step within this fraction of the median.
PERIOD_TOLERANCE = 0.01


class RecordingError(ConfigError):
    """A recording calibrate cannot use; the message names the column, row and value."""


# ---- the recording -----------------------------------------------------------------------------

#: Recording columns calibrate reads: name → (Recording field, scale to SI, what it is).
COLUMNS = {
    "time_s": ("time_s", 1.0, "sample time [s]"),
    "gap_meas_mm": ("gap_meas_m", 1e-3, "measured gap [mm]"),
    "gap_meas_m": ("gap_meas_m", 1.0, "measured gap [m]"),
    "sensor_V": ("sensor_V", 1.0, "position sensor's output [V] (0 V on the post)"),
    "current_A": ("current_A", 1.0, "measured coil current [A]"),
    "voltage_V": ("voltage_V", 1.0, "amplifier voltage [V]"),
    "ref_mm": ("ref_m", 1e-3, "reference gap [mm]"),
    "ref_m": ("ref_m", 1.0, "reference gap [m]"),
    "current_cmd_A": ("current_cmd_A", 1.0, "current command [A]"),
}
_GAP_COLUMNS = ("gap_meas_mm", "gap_meas_m", "sensor_V")
#: the twin's trace.csv logs the coil current both true (current_A) and as the ADC read it
TWIN_MEASURED_CURRENT = "current_meas_A"
_REQUIRED = ("time_s", "current_A", "voltage_V")
#: A .mat file without a column map: QUARC's layout, time first, then these rows.
MAT_DEFAULT_ROWS = ("time_s", "gap_meas_mm", "current_A", "voltage_V", "ref_mm", "current_cmd_A")


@dataclass(frozen=True)
class Recording:
    """A rig's run on a uniform time grid, in SI units, time from the first sample.

    ``gap_meas_m`` is the gap the rig's software computed, x_meas = T_b − K_r·V_sensor
    (from ``sensor_V`` when the file holds volts).  ``current_A`` is the measured current,
    ``voltage_V`` the amplifier's.  ``columns`` are the file's columns that were read.
    """

    time_s: np.ndarray
    gap_meas_m: np.ndarray
    current_A: np.ndarray
    voltage_V: np.ndarray
    rate_hz: float
    ref_m: np.ndarray | None = None
    current_cmd_A: np.ndarray | None = None
    source: str = ""
    columns: tuple[str, ...] = ()

    def __post_init__(self):
        n = len(self.time_s)
        for name in ("gap_meas_m", "current_A", "voltage_V", "ref_m", "current_cmd_A"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise RecordingError(f"Recording.{name} has {len(value)} samples; time_s has {n}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise RecordingError(f"Recording.rate_hz = {self.rate_hz!r}: must be a number > 0 Hz")

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def duration_s(self) -> float:
        return len(self) * self.period_s


def load_recording(path: Path | str, column_map: Mapping[str, str | int] | None = None,
                   expected_rate_hz: float | None = None, *, mat_variable: str | None = None) -> Recording:
    """Read a recording from CSV or QUARC's ``.mat`` layout, checked.

    Parameters
    ----------
    path : a ``.csv`` with a header line of column names (``COLUMNS``), or a ``.mat`` whose
        matrix holds time in its first row and one signal per further row (QUARC's "To File").
    column_map : our column name → the file's column name (CSV) or row number (``.mat``,
        counted as MATLAB does: row 1 is time).  Unmapped CSV columns are looked up by our
        names; a ``.mat`` without a map holds ``MAT_DEFAULT_ROWS`` in that order.
    expected_rate_hz : the rate the recording must have (None: any the twin can run).
    mat_variable : the ``.mat`` variable to read (None: the file's only matrix).

    Raises ``RecordingError`` naming the column, row or value for a missing column, a bad
    column map, a non-numeric or non-finite value, time that does not increase, a sample rate
    that is not uniform, not the expected one or not one the twin runs at, and a recording
    too short to identify anything.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    mapping = _check_column_map(column_map)
    suffix = path.suffix.lower()
    if suffix == ".mat":
        raw, where = _read_mat(path, mapping, mat_variable)
    elif suffix in (".csv", ".txt"):
        raw, where = _read_csv(path, mapping)
    else:
        raise RecordingError(f"{path}: unknown format {path.suffix!r}; calibrate reads .csv and .mat (QUARC)")
    return _build_recording(path, raw, where, expected_rate_hz)


def _check_column_map(column_map: Mapping[str, str | int] | None) -> dict[str, str | int]:
    if column_map is None:
        return {}
    if not isinstance(column_map, Mapping):
        raise RecordingError(f"column_map = {column_map!r}: must be a mapping of column names")
    out = {}
    for key, value in column_map.items():
        if key not in COLUMNS:
            raise RecordingError(f"column_map: {key!r} is not a recording column; allowed: {', '.join(COLUMNS)}")
        if isinstance(value, bool) or not isinstance(value, (str, int)) or value == "":
            raise RecordingError(f"column_map[{key!r}] = {value!r}: must be a column name (CSV) or a row number (.mat)")
        out[key] = value
    targets = list(out.values())
    for key, value in out.items():
        if targets.count(value) > 1:
            others = [k for k, v in out.items() if v == value and k != key]
            raise RecordingError(f"column_map[{key!r}] = {value!r}: the same file column as {', '.join(others)}")
    return out


def _read_csv(path: Path, mapping: dict) -> tuple[dict[str, np.ndarray], dict]:
    """Columns by our names, from a CSV file with a header line; blank lines are skipped."""
    with open(path, newline="", encoding="utf-8-sig") as f:
        lines = [(number, row) for number, row in enumerate(csv.reader(f), start=1) if any(c.strip() for c in row)]
    if not lines:
        raise RecordingError(f"{path.name}: empty file: a header line of column names is needed")
    header = [cell.strip() for cell in lines[0][1]]
    if TWIN_MEASURED_CURRENT in header and "current_A" not in mapping:
        mapping = mapping | {"current_A": TWIN_MEASURED_CURRENT}  # a twin trace: its current_A is the truth
    for key, value in mapping.items():
        if isinstance(value, int):
            raise RecordingError(f"column_map[{key!r}] = {value!r}: a CSV column is given by its name, not a number")
        if value not in header:
            raise RecordingError(f"column_map[{key!r}] = {value!r}: {path.name} has no column {value!r}; "
                                 f"it has: {', '.join(header)}")
    body = lines[1:]
    numbers = np.array([number for number, _ in body], dtype=int)
    raw, where = {}, {}
    for name in COLUMNS:
        source = mapping.get(name, name)
        if source not in header:
            continue
        index = header.index(source)
        values = np.empty(len(body))
        for r, (number, row) in enumerate(body):
            cell = row[index].strip() if index < len(row) else ""
            try:
                values[r] = float(cell)
            except ValueError:
                raise RecordingError(f"{path.name}: column {source!r}, line {number}: {cell!r} is not a number") from None
        raw[name] = values
        where[name] = (f"column {source!r}", "line", numbers)
    return raw, where


def _read_mat(path: Path, mapping: dict, variable: str | None) -> tuple[dict[str, np.ndarray], dict]:
    """Rows by our names, from QUARC's layout: a matrix with time in row 1, a signal per row."""
    try:
        content = scipy.io.loadmat(str(path))
    except Exception as error:  # scipy raises several types for a damaged file
        raise RecordingError(f"{path.name}: not a readable .mat file ({error})") from None
    matrices = {k: v for k, v in content.items() if not k.startswith("__") and isinstance(v, np.ndarray)
                and v.ndim == 2 and v.dtype.kind in "fiu"}
    if variable is not None:
        if variable not in matrices:
            raise RecordingError(f"{path.name}: no numeric matrix {variable!r}; it holds: {', '.join(matrices) or 'none'}")
        name, matrix = variable, matrices[variable]
    elif len(matrices) == 1:
        name, matrix = next(iter(matrices.items()))
    else:
        raise RecordingError(f"{path.name}: {len(matrices)} numeric matrices ({', '.join(matrices) or 'none'}); "
                             "name the one to read (mat_variable)")
    nrows, ncols = matrix.shape
    if nrows > ncols:
        raise RecordingError(f"{path.name}: matrix {name!r} is {nrows}×{ncols}; QUARC's layout has one row per "
                             "signal (time first) and one column per sample: transpose it")
    for key, value in mapping.items():
        if not isinstance(value, int):
            raise RecordingError(f"column_map[{key!r}] = {value!r}: a .mat signal is given by its row number "
                                 "(row 1 is time)")
        if not 1 <= value <= nrows:
            raise RecordingError(f"column_map[{key!r}] = {value}: matrix {name!r} has rows 1–{nrows} (row 1 is time)")
    if mapping:
        rows = {"time_s": 1} | dict(mapping)
        clash = [k for k, v in mapping.items() if v == rows["time_s"] and k != "time_s"]
        if clash:
            raise RecordingError(f"column_map[{clash[0]!r}] = {rows['time_s']}: that row is time_s")
    else:
        rows = {n: i + 1 for i, n in enumerate(MAT_DEFAULT_ROWS) if i < nrows}
    numbers = np.arange(1, ncols + 1)
    raw = {key: np.asarray(matrix[row - 1], dtype=float) for key, row in rows.items()}
    where = {key: (f"row {row} of {name!r}", "column", numbers) for key, row in rows.items()}
    return raw, where


def _build_recording(path: Path, raw: dict[str, np.ndarray], where: dict, expected_rate_hz: float | None) -> Recording:
    """The checks, then SI units; ``where[name]`` says how to point at a sample of a column."""
    _check_columns(path.name, raw)
    _check_finite(path.name, raw, where)
    rate = _check_time(path.name, raw["time_s"], where["time_s"], expected_rate_hz)
    si = {}
    for column, values in raw.items():
        field_name, scale, _ = COLUMNS[column]
        si.setdefault(field_name, values * scale)  # the first of gap_meas_mm, gap_meas_m, sensor_V wins
    if "gap_meas_m" not in si:  # the sensor's volts, read as the rig's software does
        si["gap_meas_m"] = nominal_params().travel_m - SensorParams().readout_m_per_V * si["sensor_V"]
    t = si["time_s"]
    return Recording(time_s=t - t[0], gap_meas_m=si["gap_meas_m"], current_A=si["current_A"],
                     voltage_V=si["voltage_V"], rate_hz=rate, ref_m=si.get("ref_m"),
                     current_cmd_A=si.get("current_cmd_A"), source=str(path), columns=tuple(raw))


def _check_columns(name: str, raw: dict[str, np.ndarray]) -> None:
    for column in _REQUIRED:
        if column not in raw:
            raise RecordingError(f"{name}: no column {column!r} ({COLUMNS[column][2]}); "
                                 f"it has: {', '.join(raw) or 'none'} (map one with column_map)")
    if not any(c in raw for c in _GAP_COLUMNS):
        raise RecordingError(f"{name}: no measured gap: a column gap_meas_mm (or gap_meas_m, or sensor_V) is needed; "
                             f"it has: {', '.join(raw)} (map one with column_map)")


def _check_finite(name: str, raw: dict[str, np.ndarray], where: dict) -> None:
    for column, values in raw.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            label, unit, numbers = where[column]
            raise RecordingError(f"{name}: {label} ({column}), {unit} {numbers[bad[0]]}: {values[bad[0]]!r}; "
                                 f"every value must be a finite number ({bad.size} are not)")


def _check_time(name: str, t: np.ndarray, where: tuple, expected_rate_hz: float | None) -> float:
    """The sample rate [Hz]: increasing, uniform within ``PERIOD_TOLERANCE``, the one expected,
    a whole number of physics steps per sample, and long enough."""
    label, unit, numbers = where
    if t.size < 2:
        raise RecordingError(f"{name}: {t.size} sample(s); calibrate needs at least {MIN_DURATION_S:g} s of data")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = bad[0] + 1
        raise RecordingError(f"{name}: {label} (time_s), {unit} {numbers[k]}: t = {t[k]!r} s is not after "
                             f"{unit} {numbers[k - 1]} (t = {t[k - 1]!r} s); time must increase")
    period = float(np.median(steps))
    off = np.flatnonzero(np.abs(steps - period) > PERIOD_TOLERANCE * period)
    if off.size:
        k = off[0] + 1
        raise RecordingError(f"{name}: {label} (time_s), {unit} {numbers[k]}: a step of {steps[k - 1] * 1e3:.6g} ms; "
                             f"the recording must be sampled uniformly, every {period * 1e3:.6g} ms "
                             f"(±{PERIOD_TOLERANCE:.0%})")
    rate = 1.0 / period
    if expected_rate_hz is not None:
        if isinstance(expected_rate_hz, bool) or not (isinstance(expected_rate_hz, (int, float))
                                                      and expected_rate_hz > 0):
            raise RecordingError(f"rate_hz = {expected_rate_hz!r}: must be a number > 0 Hz")
        if abs(rate - expected_rate_hz) > PERIOD_TOLERANCE * expected_rate_hz:
            raise RecordingError(f"{name}: time_s steps by {period * 1e3:.6g} ms ({rate:.6g} Hz), "
                                 f"but the rate asked for is {expected_rate_hz:g} Hz")
    timestep = physics_step_s()
    n_sub = round(period / timestep)
    if n_sub < 1 or abs(n_sub * timestep - period) > PERIOD_TOLERANCE * period:
        raise RecordingError(f"{name}: sampled at {rate:.6g} Hz; the twin's control period must be a whole number "
                             f"of its {timestep * 1e3:g} ms physics steps ({1 / timestep:g}/n Hz)")
    rate = 1.0 / (n_sub * timestep)
    if t.size / rate < MIN_DURATION_S:
        raise RecordingError(f"{name}: {t.size / rate:.3g} s of data ({t.size} samples at {rate:g} Hz); "
                             f"calibrate needs at least {MIN_DURATION_S:g} s to fit and to hold a part out")
    return rate


# ---- the sensor, as twin.sensor states it ------------------------------------------------------

def measured_gap_m(gap_m, gain_m_per_V: float, offset_m: float, travel_m: float, readout_m_per_V: float):
    """x_meas = T_b − (K_r/K_s)·(T_b − x_b − x_o): ``twin.sensor`` without noise and ADC."""
    return travel_m - (readout_m_per_V / gain_m_per_V) * (travel_m - gap_m - offset_m)


def true_gap_m(gap_meas_m, gain_m_per_V: float, offset_m: float, travel_m: float, readout_m_per_V: float):
    """x_b = T_b − x_o − (K_s/K_r)·(T_b − x_meas): the inverse of ``measured_gap_m``."""
    return travel_m - offset_m - (gain_m_per_V / readout_m_per_V) * (travel_m - gap_meas_m)


# ---- the transport delay, from the current loop ------------------------------------------------

@dataclass(frozen=True)
class DelayFit:
    """The delay on the current command, found from the PI current loop (module docstring).

    ``rms_by_delay_V[n]`` is the RMS residual of ΔV[k] with a delay of n samples; ``samples``
    minimises it, and ``next_best_ratio`` is the second-smallest RMS over the smallest.
    """

    samples: int
    delay_ms: float
    kp_V_per_A: float
    ki_V_per_A_s: float
    rms_V: float
    next_best_ratio: float
    rms_by_delay_V: tuple[float, ...]
    used_samples: int
    design_kp_V_per_A: float
    design_ki_V_per_A_s: float


def fit_delay(recording: Recording, max_delay_s: float = MAX_DELAY_S,
              voltage_limit_V: float | None = None) -> DelayFit:
    """ΔV[k] = K_p·Δe[k] + K_i·T·e[k−1], e[k] = clip(I_cmd[k − n], 0, 3 A) − I_meas[k], for each n.

    Samples where V[k] or V[k−1] is at the rail are left out (the PI law is not linear
    there), and so are the first n_max + 1 samples, so every delay is scored on the same set.
    """
    if recording.current_cmd_A is None:
        raise RecordingError(f"{Path(recording.source).name or 'the recording'}: no current_cmd_A column; "
                             "the delay is only observable with the current command recorded")
    params = nominal_params()
    limit = params.voltage_limit_V if voltage_limit_V is None else voltage_limit_V
    dt = recording.period_s
    n_max = max(0, int(round(max_delay_s / dt)))
    v, i_meas = recording.voltage_V, recording.current_A
    low, high = CURRENT_COMMAND_LIMITS_A
    command = np.clip(recording.current_cmd_A, low, high)
    k = np.arange(n_max + 1, len(recording))
    inside = (np.abs(v[k]) < limit * (1 - 1e-9)) & (np.abs(v[k - 1]) < limit * (1 - 1e-9))
    k = k[inside]
    if k.size < 100:
        raise RecordingError(f"{Path(recording.source).name}: only {k.size} samples with the voltage inside the "
                             f"±{limit:g} V rail; too few to find the delay")
    dv = v[k] - v[k - 1]
    rms, gains, inliers = [], [], []
    for n in range(n_max + 1):
        e = command[k - n] - i_meas[k]
        e_prev = command[k - 1 - n] - i_meas[k - 1]
        a = np.column_stack([e - e_prev, dt * e_prev])
        coef, kept = _trimmed_lstsq(a, dv)
        residual = dv - a @ coef
        rms.append(float(np.sqrt(np.mean(np.square(residual[kept])))))
        gains.append(coef)
        inliers.append(int(kept.sum()))
    order = np.argsort(rms)
    best = int(order[0])
    design = design_current_loop(params)
    ratio = rms[order[1]] / rms[best] if len(rms) > 1 and rms[best] > 0 else math.inf
    return DelayFit(samples=best, delay_ms=best * dt * 1e3, kp_V_per_A=float(gains[best][0]),
                    ki_V_per_A_s=float(gains[best][1]), rms_V=rms[best], next_best_ratio=float(ratio),
                    rms_by_delay_V=tuple(rms), used_samples=inliers[best],
                    design_kp_V_per_A=design.kp_V_per_A, design_ki_V_per_A_s=design.ki_V_per_A_s)


def _trimmed_lstsq(a: np.ndarray, b: np.ndarray, blocks: int = 10, passes: int = 5, cut: float = 6.0):
    """Least squares that samples breaking the law (a lost sample, the amplifier switched off
    for a while) do not steer: it starts from the median of the fits to ``blocks`` contiguous
    blocks (robust to a bad stretch shorter than half of them), then refits without the
    samples beyond ``cut`` robust σ (1.4826·MAD) until the set is stable.
    Returns (coefficients, mask of the samples kept)."""
    edges = np.linspace(0, b.size, blocks + 1).astype(int)
    parts = [np.linalg.lstsq(a[i:j], b[i:j], rcond=None)[0] for i, j in zip(edges[:-1], edges[1:])
             if j - i > a.shape[1]]
    coef = np.median(parts, axis=0) if parts else np.linalg.lstsq(a, b, rcond=None)[0]
    kept = np.ones(b.size, dtype=bool)
    floor = 1e-12 * float(np.max(np.abs(b)) or 1.0)
    for _ in range(passes):
        residual = b - a @ coef
        sigma = 1.4826 * float(np.median(np.abs(residual - np.median(residual))))
        new = np.abs(residual) <= cut * max(sigma, floor)
        if new.sum() < a.shape[1] + 2:
            break
        coef = np.linalg.lstsq(a[new], b[new], rcond=None)[0]
        if np.array_equal(new, kept):
            break
        kept = new
    return coef, kept


# ---- seeds --------------------------------------------------------------------------------------

def coil_seed(recording: Recording, sense_resistance_ohm: float) -> tuple[float, float]:
    """(R_c, L_c) from I[k+1] = a·I[k] + b·V[k], a = e^(−R·T/L), b = (1 − a)/R, R = R_c + R_s.

    The coil's exact zero-order-hold discretisation, fitted by linear least squares: a seed
    only, biased by the closed loop (V[k] answers the quantisation error of I_meas[k]; a few %
    on L_c); a fit that is not a first-order lag falls back to the model's values.
    """
    i, v = recording.current_A, recording.voltage_V
    a_matrix = np.column_stack([i[:-1], v[:-1]])
    (a, b), *_ = np.linalg.lstsq(a_matrix, i[1:], rcond=None)
    params = nominal_params()
    if not (0 < a < 1 and b > 0):
        return params.coil_resistance_ohm, params.inductance_H
    resistance = (1 - a) / b
    inductance = -resistance * recording.period_s / math.log(a)
    if resistance <= sense_resistance_ohm:
        return params.coil_resistance_ohm, params.inductance_H
    return resistance - sense_resistance_ohm, inductance


def force_balance_km(gap_m: np.ndarray, current_A: np.ndarray, mass_kg: float, gravity_m_s2: float) -> float:
    """K_m = 2·M·g/mean(I²/x_b²): the mean of M·ẍ_b = M·g − K_m·I²/(2x_b²) over a levitating run."""
    return 2 * mass_kg * gravity_m_s2 / float(np.mean(np.square(current_A / gap_m)))


#: Resting on the post: the measured gap within this of the resting level [m] ...
REST_BAND_M = 0.05e-3
#: ... and varying by at most twice that over ± this [s] ...
REST_FLAT_S = 0.02
#: ... with the magnet's pull K_m·I²/(2·x_meas²) below this fraction of the weight ...
REST_FORCE_FRACTION = 0.8
#: ... and the level within this of T_b (a larger sensor offset is not looked for) [m].
REST_RANGE_M = 2e-3
#: Fewer resting samples than this are not used.
REST_MIN_SAMPLES = 20


def resting_samples(recording: Recording, km: float, mass_kg: float, gravity_m_s2: float) -> np.ndarray:
    """The samples with the ball resting on the post, where x_b = T_b: before lift-off, or
    after the ball was put down.

    Resting: the magnet's pull K_m·I²/(2·x_meas²) (at the seed K_m) below
    ``REST_FORCE_FRACTION`` of M·g (a levitating ball is held by F = M·g), the measured gap
    flat (spread ≤ 2·``REST_BAND_M`` over ±``REST_FLAT_S``) and within ``REST_BAND_M`` of the
    median of such samples, which must lie within ``REST_RANGE_M`` of T_b.  Empty if there are
    fewer than ``REST_MIN_SAMPLES``.
    """
    gap, current = recording.gap_meas_m, recording.current_A
    travel = nominal_params().travel_m
    half = max(1, int(round(REST_FLAT_S * recording.rate_hz)))
    spread = (scipy.ndimage.maximum_filter1d(gap, 2 * half + 1, mode="nearest")
              - scipy.ndimage.minimum_filter1d(gap, 2 * half + 1, mode="nearest"))
    with np.errstate(divide="ignore"):
        pull = km * np.square(current / gap) / 2
    candidate = ((pull < REST_FORCE_FRACTION * mass_kg * gravity_m_s2) & (spread <= 2 * REST_BAND_M)
                 & (np.abs(gap - travel) < REST_RANGE_M))
    if candidate.sum() < REST_MIN_SAMPLES:
        return np.empty(0, dtype=int)
    level = float(np.median(gap[candidate]))
    resting = np.flatnonzero(candidate & (np.abs(gap - level) <= REST_BAND_M))
    return resting if resting.size >= REST_MIN_SAMPLES else np.empty(0, dtype=int)


@functools.lru_cache(maxsize=1)
def post_rest_gap_m() -> float:
    """The twin's gap with the ball at rest on the post, no current: T_b less the contact's sink."""
    model = load_model()
    data = mujoco.MjData(model)
    joint = model.joint(GAP_JOINT)
    data.qpos[joint.qposadr[0]] = nominal_params().travel_m
    mujoco.mj_step(model, data, int(round(0.2 / model.opt.timestep)))
    return float(data.qpos[joint.qposadr[0]])


# ---- windows ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Windows:
    """Windows of ``length`` samples starting at ``start``; the motion is fitted where ``airborne``."""

    start: np.ndarray
    length: int
    airborne: np.ndarray

    def __post_init__(self):
        if self.length < 3:
            raise ValueError(f"Windows.length = {self.length}: must be ≥ 3 samples")
        if len(self.start) != len(self.airborne):
            raise ValueError("Windows.start and Windows.airborne must have one entry per window")

    def __len__(self) -> int:
        return len(self.start)

    def indices(self) -> np.ndarray:
        """Sample index of every window's every sample, (windows × length)."""
        return _sample_indices(self.start, self.length)


def _sample_indices(start: np.ndarray, length: int) -> np.ndarray:
    return start[:, None] + np.arange(length)[None, :]


def make_windows(recording: Recording, first: int, stop: int, length: int, max_windows: int | None = None,
                 post_gap_m: float | None = None) -> Windows:
    """Back-to-back windows of ``length`` samples in [first, stop), at most ``max_windows``
    (evenly spread); a window is airborne if its measured gap stays ``POST_MARGIN_M`` below
    ``post_gap_m`` (default: the recording's largest measured gap)."""
    starts = np.arange(first, stop - length + 1, length)
    if max_windows is not None and starts.size > max_windows:
        starts = starts[np.round(np.linspace(0, starts.size - 1, max_windows)).astype(int)]
    top = float(np.max(recording.gap_meas_m)) if post_gap_m is None else post_gap_m
    gaps = recording.gap_meas_m[_sample_indices(starts, length)]
    airborne = np.all(gaps < top - POST_MARGIN_M, axis=1) & np.all(gaps > POST_MARGIN_M, axis=1)
    return Windows(starts, length, airborne)


# ---- the twin, many windows at once -------------------------------------------------------------

def _default_threads() -> int:
    """The cores this process may run on, at most 8."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, 8))


class TwinBatch:
    """The twin's windows as one ``mujoco.rollout`` batch.

    Window w starts at sample k_w from (x_b, ẋ_b, I) and runs under the recorded voltages
    V[k_w], …, V[k_w + W − 2], each held for the n = T/h physics steps of one sample; it
    returns x_b and I at samples k_w, …, k_w + W − 1.

    Every model gets MjData of its own: the electromagnet plugin caches its constants in
    mjData when the data is made, so a rollout of a model on data made from another would
    run with the other's constants.
    """

    _CACHE = 16

    def __init__(self, recording: Recording, windows: Windows, nthread: int | None = None):
        model = load_model()
        self.n_sub = steps_per_period(recording.period_s, model.opt.timestep)
        self.windows = windows
        volts = recording.voltage_V[windows.indices()[:, :-1]]
        self._control = np.ascontiguousarray(np.repeat(volts, self.n_sub, axis=1)[:, :, None])
        self._nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        joint, actuator = model.joint(GAP_JOINT), model.actuator(COIL_ACTUATOR)
        self._i_gap = 1 + int(joint.qposadr[0])
        self._i_vel = 1 + model.nq + int(joint.dofadr[0])
        self._i_cur = 1 + model.nq + model.nv + int(model.actuator_actadr[actuator.id])
        self._time = recording.time_s[windows.start]
        self._nthread = _default_threads() if nthread is None else nthread
        self._pool = mujoco.rollout.Rollout(nthread=self._nthread)
        self._models: dict[tuple, tuple[mujoco.MjModel, list[mujoco.MjData]]] = {}
        self.rollouts = 0

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._models.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _model(self, plant: Mapping[str, float]) -> tuple[mujoco.MjModel, list[mujoco.MjData]]:
        key = tuple(sorted(plant.items()))
        if key not in self._models:
            if len(self._models) >= self._CACHE:
                self._models.pop(next(iter(self._models)))
            model = load_model(**plant)
            self._models[key] = (model, [mujoco.MjData(model) for _ in range(self._nthread)])
        return self._models[key]

    def run(self, plant: Mapping[str, float], gap_m: np.ndarray, velocity_m_s: np.ndarray,
            current_A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_b, I) at every window's samples, (windows × W) each, from the given initial states."""
        model, datas = self._model(plant)
        n = len(self.windows)
        initial = np.zeros((n, self._nstate))
        initial[:, 0] = self._time
        initial[:, self._i_gap] = gap_m
        initial[:, self._i_vel] = velocity_m_s
        initial[:, self._i_cur] = current_A
        state, _ = self._pool.rollout(model, datas, initial, self._control)
        self.rollouts += 1
        sampled = state[:, self.n_sub - 1::self.n_sub, :]
        gap = np.concatenate([gap_m[:, None], sampled[:, :, self._i_gap]], axis=1)
        current = np.concatenate([current_A[:, None], sampled[:, :, self._i_cur]], axis=1)
        return gap, current


# ---- the multiple-shooting problem --------------------------------------------------------------

#: Forward-difference steps: ln of a plugin constant, and the initial states (gap [mm],
#: velocity [mm/s], current [A]).  The sensor's columns are analytic.
_STEP_LOG = 1e-6
_STEP_STATE = (1e-6, 1e-4, 1e-6)


@dataclass(frozen=True)
class Constants:
    """Every constant the fit can touch, in ``QUANTITIES`` units (``delay_ms`` apart)."""

    km: float
    coil_resistance_ohm: float
    inductance_H: float
    mass_kg: float
    sensor_gain_mm_per_V: float
    sensor_offset_mm: float

    def __post_init__(self):
        for name in ("km", "coil_resistance_ohm", "inductance_H", "mass_kg", "sensor_gain_mm_per_V"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} {QUANTITIES[name][0]}: must be a finite number > 0")
        if not math.isfinite(self.sensor_offset_mm):
            raise ValueError(f"sensor_offset_mm = {self.sensor_offset_mm!r} mm: must be a finite number")

    def plant(self) -> dict[str, float]:
        """``twin.load_model`` keywords."""
        return {name: float(getattr(self, name)) for name in PLANT_NAMES}

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PLANT_NAMES + SENSOR_NAMES}

    def replace(self, **values: float) -> Constants:
        return Constants(**(self.as_dict() | values))

    @property
    def readout_ratio(self) -> float:
        """K_r/K_s, the measured gap's change per metre of true gap."""
        return SensorParams().readout_m_per_V / (self.sensor_gain_mm_per_V * 1e-3)

    def measured_gap_m(self, gap_m):
        """``measured_gap_m`` with this sensor, about the model's T_b."""
        return measured_gap_m(gap_m, self.sensor_gain_mm_per_V * 1e-3, self.sensor_offset_mm * 1e-3,
                              nominal_params().travel_m, SensorParams().readout_m_per_V)

    def true_gap_m(self, gap_meas_m):
        """``true_gap_m`` with this sensor, about the model's T_b."""
        return true_gap_m(gap_meas_m, self.sensor_gain_mm_per_V * 1e-3, self.sensor_offset_mm * 1e-3,
                          nominal_params().travel_m, SensorParams().readout_m_per_V)


def nominal_constants() -> Constants:
    """The model's constants and Quanser's sensor (K_s = 2.83 mm/V, no offset)."""
    params, sensor = nominal_params(), SensorParams()
    return Constants(km=params.km, coil_resistance_ohm=params.coil_resistance_ohm, inductance_H=params.inductance_H,
                     mass_kg=params.mass_kg, sensor_gain_mm_per_V=sensor.sensitivity_m_per_V * 1e3,
                     sensor_offset_mm=sensor.offset_m * 1e3)


class _Shooting:
    """The whitened multiple-shooting residual and its Jacobian (module docstring).

    Unknowns z = [θ | x_b0 [mm] of airborne windows | ẋ_b0 [mm/s] of airborne windows | I_0 [A]
    of every window], θ_j = ln(c_j/c_j,ref) for a constant c_j > 0, the offset in mm.  Windows
    not airborne start on the post at rest; only their current is fitted.
    """

    def __init__(self, recording: Recording, batch: TwinBatch, names: Sequence[str], reference: Constants,
                 sigma_gap_m: float, sigma_current_A: float, post_samples: np.ndarray | None = None):
        self.recording, self.batch, self.names = recording, batch, tuple(names)
        self.reference = reference
        self.sigma = (sigma_gap_m, sigma_current_A)
        windows = batch.windows
        self.air = np.flatnonzero(windows.airborne)
        self.ground = np.setdiff1d(np.arange(len(windows)), self.air)
        self.n_windows, self.n_air, self.length = len(windows), self.air.size, windows.length
        self.p = len(self.names)
        self.index = windows.indices()
        self.travel_m = nominal_params().travel_m
        self.measured_gap = recording.gap_meas_m[self.index[self.air]]
        self.measured_current = recording.current_A[self.index]
        self.post = np.empty(0, dtype=int) if post_samples is None else np.asarray(post_samples, dtype=int)
        self.post_gap_m = post_rest_gap_m()
        self.measured_post = recording.gap_meas_m[self.post]
        self._last = None  # (z, prediction) of the last rollout
        self._blocks = None  # (z, local blocks) of the last ``local_blocks``
        self._sensitivity = None  # (z, ∂s*/∂θ) of the last ``projected_columns``

    # -- unknowns
    def constants(self, theta: np.ndarray) -> Constants:
        values = {}
        for name, t in zip(self.names, theta):
            ref = getattr(self.reference, name)
            values[name] = ref + t if name == "sensor_offset_mm" else ref * math.exp(t)
        return self.reference.replace(**values)

    def theta(self, constants: Constants) -> np.ndarray:
        out = []
        for name in self.names:
            value, ref = getattr(constants, name), getattr(self.reference, name)
            out.append(value - ref if name == "sensor_offset_mm" else math.log(value / ref))
        return np.array(out, dtype=float)

    def split(self, z: np.ndarray):
        p, a, n = self.p, self.n_air, self.n_windows
        return z[:p], z[p:p + a], z[p + a:p + 2 * a], z[p + 2 * a:p + 2 * a + n]

    def initial_states(self, z: np.ndarray):
        """(x_b0 [m], ẋ_b0 [m/s], I_0 [A]) of every window."""
        _, x_mm, v_mm_s, current = self.split(z)
        gap = np.full(self.n_windows, self.travel_m)
        velocity = np.zeros(self.n_windows)
        gap[self.air], velocity[self.air] = x_mm * 1e-3, v_mm_s * 1e-3
        return gap, velocity, current.copy()

    def guess(self, constants: Constants, fit_samples: int = 15) -> np.ndarray:
        """z from the data: the gap and its slope by a quadratic fit of the first samples,
        through the sensor's inverse at ``constants``; the measured current."""
        k = min(fit_samples, self.length)
        t = np.arange(k) * self.recording.period_s
        gap = constants.true_gap_m(self.recording.gap_meas_m[self.index[self.air, :k]])
        x0 = np.empty(self.n_air)
        v0 = np.empty(self.n_air)
        if self.n_air:
            design = np.column_stack([np.ones(k), t, t * t])
            coef, *_ = np.linalg.lstsq(design, gap.T, rcond=None)
            x0, v0 = coef[0], coef[1]
        current = self.recording.current_A[self.batch.windows.start]
        return np.concatenate([self.theta(constants), x0 * 1e3, v0 * 1e3, current])

    # -- prediction and residual
    def predict(self, z: np.ndarray):
        """(x̂_meas [m] of airborne windows, x_b [m], Î [A] of every window) at z."""
        key = z.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        constants = self.constants(z[:self.p])
        gap, current = self.batch.run(constants.plant(), *self.initial_states(z))
        gap_meas = constants.measured_gap_m(gap[self.air])
        self._last = (key, (gap_meas, gap, current))
        return gap_meas, gap, current

    def post_prediction(self, z: np.ndarray) -> np.ndarray:
        """x̂_meas of the samples with the ball resting on the post, at the twin's rest gap."""
        constants = self.constants(z[:self.p])
        return np.full(self.post.size, constants.measured_gap_m(self.post_gap_m))

    def residual(self, z: np.ndarray) -> np.ndarray:
        gap_meas, _, current = self.predict(z)
        return np.concatenate([((gap_meas - self.measured_gap) / self.sigma[0]).ravel(),
                               ((current - self.measured_current) / self.sigma[1]).ravel(),
                               (self.post_prediction(z) - self.measured_post) / self.sigma[0]])

    def channel_rms(self, z: np.ndarray) -> tuple[float, float]:
        """RMS of the unweighted residuals: gap [m] (airborne windows), current [A]."""
        gap_meas, _, current = self.predict(z)
        gap_error = np.concatenate([(gap_meas - self.measured_gap).ravel(), self.post_prediction(z) - self.measured_post])
        gap_rms = float(np.sqrt(np.mean(np.square(gap_error)))) if gap_error.size else math.nan
        return gap_rms, float(np.sqrt(np.mean(np.square(current - self.measured_current))))

    # -- Jacobian
    def _plant_column(self, z: np.ndarray, name: str, step: float):
        """(∂x̂_meas, ∂Î)/∂ln c for a plugin constant, by one perturbed rollout."""
        constants = self.constants(z[:self.p])
        bumped = constants.replace(**{name: getattr(constants, name) * math.exp(step)})
        gap, current = self.batch.run(bumped.plant(), *self.initial_states(z))
        _, gap0, current0 = self.predict(z)
        scale = constants.readout_ratio
        return scale * (gap[self.air] - gap0[self.air]) / step, (current - current0) / step

    def global_columns(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """∂r/∂θ for ``names`` (default: the fitted constants), dense (rows × names)."""
        names = self.names if names is None else tuple(names)
        constants = self.constants(z[:self.p])
        _, gap0, _ = self.predict(z)
        scale = constants.readout_ratio
        columns = []
        for name in names:
            if name == "sensor_gain_mm_per_V":  # ∂x̂/∂ln K_s = (K_r/K_s)·(T_b − x_b − x_o)
                d_gap = scale * (self.travel_m - gap0[self.air] - constants.sensor_offset_mm * 1e-3)
                d_current = np.zeros((self.n_windows, self.length))
                d_post = np.full(self.post.size,
                                 scale * (self.travel_m - self.post_gap_m - constants.sensor_offset_mm * 1e-3))
            elif name == "sensor_offset_mm":  # ∂x̂/∂x_o = K_r/K_s, per mm
                d_gap = np.full((self.n_air, self.length), scale * 1e-3)
                d_current = np.zeros((self.n_windows, self.length))
                d_post = np.full(self.post.size, scale * 1e-3)
            else:
                d_gap, d_current = self._plant_column(z, name, _STEP_LOG)
                d_post = np.zeros(self.post.size)
            columns.append(np.concatenate([(d_gap / self.sigma[0]).ravel(), (d_current / self.sigma[1]).ravel(),
                                           d_post / self.sigma[0]]))
        return np.column_stack(columns)

    def local_blocks(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """∂r/∂(x_b0, ẋ_b0, I_0) per window, by one rollout per state component for all windows
        at once.  Returns (gap block (airborne × W × 3), current block (windows × W × 3)); the
        gap and velocity columns of windows not airborne are zero."""
        if self._blocks is not None and self._blocks[0] == z.tobytes():
            return self._blocks[1]
        constants = self.constants(z[:self.p])
        gap_meas0, _, current0 = self.predict(z)
        gap_block = np.zeros((self.n_air, self.length, 3))
        current_block = np.zeros((self.n_windows, self.length, 3))
        x, v, i = self.initial_states(z)
        for c, step in enumerate(_STEP_STATE):
            if c < 2 and self.n_air == 0:
                continue
            xs, vs, cs = x.copy(), v.copy(), i.copy()
            if c == 0:
                xs[self.air] += step * 1e-3
            elif c == 1:
                vs[self.air] += step * 1e-3
            else:
                cs += step
            gap, current = self.batch.run(constants.plant(), xs, vs, cs)
            gap_meas = constants.measured_gap_m(gap[self.air])
            gap_block[:, :, c] = (gap_meas - gap_meas0) / step / self.sigma[0]
            current_block[:, :, c] = (current - current0) / step / self.sigma[1]
        self._blocks = (z.tobytes(), (gap_block, current_block))
        return gap_block, current_block

    def _local_factors(self, z: np.ndarray):
        """QR factors of every window's initial-state columns: (Q, R) of (airborne × 2W × 3)
        for the airborne windows (gap rows, then current rows), and of (windows × W × 1) for the
        current of the others."""
        gap_block, current_block = self.local_blocks(z)
        if self.n_air:
            air = np.linalg.qr(np.concatenate([gap_block, current_block[self.air]], axis=1))
        else:
            air = (np.empty((0, 2 * self.length, 3)), np.empty((0, 3, 3)))
        return air, np.linalg.qr(current_block[:, :, 2:3])

    def projected_columns(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """(I − Q_w·Q_wᵀ)·∂r/∂θ window by window, Q_w a basis of window w's initial-state
        columns: the Jacobian of the residual with the initial states re-solved (Golub–Pereyra,
        in Kaufman's form), and the rows whose Gram matrix is the information on θ.

        Also keeps ∂s*/∂θ = −R_w⁻¹·Q_wᵀ·∂r/∂θ, how the optimal initial states move with θ, to
        predict them at the next θ (``predict_states``)."""
        dense = self.global_columns(z, names)
        (air_q, air_r), (ground_q, ground_r) = self._local_factors(z)
        w, a, n = self.length, self.n_air, self.n_windows
        out = dense.copy()
        gap_part = dense[:a * w].reshape(a, w, -1)
        current_part = dense[a * w:(a + n) * w].reshape(n, w, -1)
        ground = self.ground
        projected_current = current_part.copy()
        sensitivity = np.zeros((n, 3, dense.shape[1]))
        if a:
            stacked = np.concatenate([gap_part, current_part[self.air]], axis=1)
            coefficients = np.swapaxes(air_q, 1, 2) @ stacked
            sensitivity[self.air] = -np.linalg.solve(air_r, coefficients)
            stacked = stacked - air_q @ coefficients
            out[:a * w] = stacked[:, :w].reshape(a * w, -1)
            projected_current[self.air] = stacked[:, w:]
        if ground.size:
            q = ground_q[ground]
            coefficients = np.swapaxes(q, 1, 2) @ current_part[ground]
            sensitivity[ground, 2:3] = -coefficients / ground_r[ground]
            projected_current[ground] = current_part[ground] - q @ coefficients
        out[a * w:(a + n) * w] = projected_current.reshape(n * w, -1)
        if names is None:
            self._sensitivity = (z.copy(), sensitivity)
        return out  # the post rows have no initial state to eliminate

    def predict_states(self, z: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """z at the constants θ with the initial states moved to first order from the last
        ``projected_columns`` point, s*(θ) ≈ s*(θ₀) + ∂s*/∂θ·(θ − θ₀); unchanged without one."""
        p, a = self.p, self.n_air
        out = z.copy()
        out[:p] = theta
        if self._sensitivity is None:
            return out
        z0, sensitivity = self._sensitivity
        move = sensitivity @ (theta - z0[:p])
        out[p:p + a] = z0[p:p + a] + move[self.air, 0]
        out[p + a:p + 2 * a] = z0[p + a:p + 2 * a] + move[self.air, 1]
        out[p + 2 * a:] = z0[p + 2 * a:] + move[:, 2]
        return out

    def marginal_information(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """S = J_θᵀJ_θ − J_θᵀJ_s·(J_sᵀJ_s)⁻¹·J_sᵀJ_θ: the information on the constants once the
        windows' initial states J_s are eliminated (the Schur complement of their block of JᵀJ)."""
        projected = self.projected_columns(z, names)
        return projected.T @ projected

    # -- the windows' initial states, for given constants
    def solve_states(self, z: np.ndarray, max_iter: int = 12, tol: float = 1e-10) -> np.ndarray:
        """z with every window's initial state at its least-squares optimum for the constants in
        z: Levenberg–Marquardt on each window's 3 (or 1) unknowns, all windows in one batch.

        The first step reuses the last initial-state Jacobian, wherever it was taken (the
        states enter nearly linearly over a window, and ``predict_states`` starts close); the
        next steps take it afresh."""
        z = z.copy()
        p, a, n, w = self.p, self.n_air, self.n_windows, self.length
        cost = self._window_costs(z)
        damping = np.full(n, 1e-6)
        for iteration in range(max_iter):
            if iteration == 0 and self._blocks is not None:
                gap_block, current_block = self._blocks[1]
            else:
                gap_block, current_block = self.local_blocks(z)
            r = self.residual(z)
            r_gap, r_current = r[:a * w].reshape(a, w), r[a * w:(a + n) * w].reshape(n, w)
            step = np.zeros((n, 3))
            # airborne windows: 3 unknowns
            if a:
                jac = np.concatenate([gap_block, current_block[self.air]], axis=1)
                res = np.concatenate([r_gap, r_current[self.air]], axis=1)
                h = np.swapaxes(jac, 1, 2) @ jac
                g = np.einsum("wkc,wk->wc", jac, res)
                diagonal = np.maximum(np.diagonal(h, axis1=1, axis2=2), 1e-30)  # Marquardt's scaling
                h = h + damping[self.air, None, None] * np.eye(3) * diagonal[:, None, :]
                step[self.air] = -np.linalg.solve(h, g[:, :, None])[:, :, 0]
            ground = self.ground
            if ground.size:
                jc = current_block[ground, :, 2]
                hh = np.sum(jc * jc, axis=1) * (1 + damping[ground])
                step[ground, 2] = -np.sum(jc * r_current[ground], axis=1) / np.maximum(hh, 1e-300)
            trial = z.copy()
            trial[p:p + a] += step[self.air, 0]
            trial[p + a:p + 2 * a] += step[self.air, 1]
            trial[p + 2 * a:] += step[:, 2]
            new_cost = self._window_costs(trial)
            better = new_cost <= cost
            accepted = z.copy()
            keep_air = better[self.air]
            accepted[p:p + a][keep_air] = trial[p:p + a][keep_air]
            accepted[p + a:p + 2 * a][keep_air] = trial[p + a:p + 2 * a][keep_air]
            accepted[p + 2 * a:][better] = trial[p + 2 * a:][better]
            gain = np.where(better, cost - new_cost, 0.0)
            damping = np.where(better, np.maximum(damping / 10, 1e-9), damping * 10)
            z = accepted
            cost = np.where(better, new_cost, cost)
            if np.sum(gain) <= tol * max(np.sum(cost), 1e-300):
                break
        return z

    def _window_costs(self, z: np.ndarray) -> np.ndarray:
        """½‖r_w‖² of every window."""
        r = self.residual(z)
        a, n, w = self.n_air, self.n_windows, self.length
        costs = 0.5 * np.sum(np.square(r[a * w:(a + n) * w].reshape(n, w)), axis=1)
        if a:
            costs[self.air] += 0.5 * np.sum(np.square(r[:a * w].reshape(a, w)), axis=1)
        return costs


class _Projected:
    """The constants' problem with the windows' initial states eliminated (variable projection).

    ``fun(θ)`` re-solves every window's initial state for θ (warm-started from the last θ) and
    returns the residual; ``jac(θ)`` is its Kaufman Jacobian.  ``least_squares`` sees θ only.
    """

    def __init__(self, problem: _Shooting, z0: np.ndarray, on_evaluation=None):
        self.problem = problem
        self.z = problem.solve_states(z0)
        self._on_evaluation = on_evaluation

    def at(self, theta: np.ndarray) -> np.ndarray:
        if not np.array_equal(theta, self.z[:self.problem.p]):
            self.z = self.problem.solve_states(self.problem.predict_states(self.z, theta))
        return self.z

    def fun(self, theta: np.ndarray) -> np.ndarray:
        r = self.problem.residual(self.at(theta))
        if self._on_evaluation is not None:
            self._on_evaluation(0.5 * float(r @ r))
        return r

    def jac(self, theta: np.ndarray) -> np.ndarray:
        return self.problem.projected_columns(self.at(theta))


def _solve(problem: _Shooting, z0: np.ndarray, on_evaluation=None, max_evaluations: int = 60):
    """least_squares over the constants (trust-region reflective), initial states projected out."""
    projected = _Projected(problem, z0, on_evaluation)
    if problem.p == 0:
        return projected.z, None
    result = scipy.optimize.least_squares(projected.fun, projected.z[:problem.p], jac=projected.jac, method="trf",
                                          x_scale="jac", xtol=1e-8, ftol=1e-9, gtol=1e-10,
                                          max_nfev=max_evaluations)
    return projected.at(result.x), result


# ---- the result ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Validation:
    """The held-out segment: prediction from states estimated on each window's first part.

    NRMSE = ‖y − ŷ‖/‖y − ȳ‖ over the predicted samples, for the gap and the current, with the
    calibrated and with the nominal constants.
    """

    start_s: float
    end_s: float
    windows: int
    estimate_s: float
    horizon_s: float
    nrmse_gap: float
    nrmse_current: float
    nominal_nrmse_gap: float
    nominal_nrmse_current: float
    time_s: np.ndarray = field(repr=False)
    measured_gap_mm: np.ndarray = field(repr=False)
    predicted_gap_mm: np.ndarray = field(repr=False)
    measured_current_A: np.ndarray = field(repr=False)
    predicted_current_A: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class Calibration:
    """What ``calibrate`` found.  Values in ``QUANTITIES`` units; ``ci95`` are half-widths.

    ``correlation`` is over ``fitted_constants`` (the delay apart: it is independent of them by
    construction).  ``confound`` is the correlation K_m would have with M if both were free.
    """

    values: dict[str, float]
    nominal: dict[str, float]
    fitted: tuple[str, ...]
    held: dict[str, str]
    ci95: dict[str, float]
    std: dict[str, float]
    correlation: np.ndarray
    confound: dict[str, float | str] | None
    delay: DelayFit | None
    validation: Validation
    sigma_gap_m: float
    sigma_current_A: float
    noise_variance_ratio: float
    degrees_of_freedom: int
    windows: int
    airborne_windows: int
    window_s: float
    resting_samples: int
    fit_end_s: float
    holdout_fraction: float
    recording: str
    columns: tuple[str, ...]
    rate_hz: float
    duration_s: float
    samples: int
    evaluations: int
    rollouts: int
    wall_time_s: float
    notes: tuple[str, ...]
    residual_time_s: np.ndarray = field(repr=False)
    residual_gap_m: np.ndarray = field(repr=False)
    residual_current_A: np.ndarray = field(repr=False)

    @property
    def fitted_constants(self) -> tuple[str, ...]:
        """The fitted constants of the twin: ``fitted`` without the delay."""
        return tuple(name for name in self.fitted if name != "delay_ms")

    def summary_text(self) -> str:
        """The fitted values for a terminal: value, unit, 95 % half-width, change from the model."""
        lines = [f"{self.recording}: {self.duration_s:.3f} s at {self.rate_hz:g} Hz, {self.windows} windows"]
        for name in self.fitted:
            unit, value, nominal = QUANTITIES[name][0], self.values[name], self.nominal[name]
            spread = f" ± {self.ci95[name]:.3g}" if name in self.ci95 else ""
            change = f" ({(value / nominal - 1) * 100:+.2f} % from the model's {nominal:.5g})" if nominal else ""
            lines.append(f"  {name:<22}{value:.6g}{spread} {unit}{change}")
        v = self.validation
        lines.append(f"  held-out NRMSE of the gap {v.nrmse_gap:.3f} (the model's constants: {v.nominal_nrmse_gap:.3f})")
        return "\n".join(lines)

    def summary(self) -> dict:
        """Everything but the arrays, JSON-ready."""
        out = {"recording": self.recording, "columns": list(self.columns), "rate_hz": self.rate_hz,
               "duration_s": self.duration_s, "samples": self.samples, "fitted": list(self.fitted), "held": self.held,
               "values": self.values, "nominal": self.nominal, "ci95": self.ci95, "std": self.std,
               "units": {name: QUANTITIES[name][0] for name in self.values},
               "correlation": {"names": list(self.fitted_constants), "matrix": self.correlation.tolist()},
               "confound": self.confound,
               "sigma_gap_um": self.sigma_gap_m * 1e6, "sigma_current_mA": self.sigma_current_A * 1e3,
               "noise_variance_ratio": self.noise_variance_ratio, "degrees_of_freedom": self.degrees_of_freedom,
               "windows": self.windows, "airborne_windows": self.airborne_windows, "window_s": self.window_s,
               "resting_samples": self.resting_samples, "fit_end_s": self.fit_end_s,
               "holdout_fraction": self.holdout_fraction, "evaluations": self.evaluations,
               "rollouts": self.rollouts, "wall_time_s": self.wall_time_s, "notes": list(self.notes)}
        v = self.validation
        out["validation"] = {k: getattr(v, k) for k in ("start_s", "end_s", "windows", "estimate_s", "horizon_s",
                                                        "nrmse_gap", "nrmse_current", "nominal_nrmse_gap",
                                                        "nominal_nrmse_current")}
        if self.delay is not None:
            d = self.delay
            out["delay"] = {"samples": d.samples, "delay_ms": d.delay_ms, "kp_V_per_A": d.kp_V_per_A,
                            "ki_V_per_A_s": d.ki_V_per_A_s, "rms_V": d.rms_V, "next_best_ratio": d.next_best_ratio,
                            "used_samples": d.used_samples, "design_kp_V_per_A": d.design_kp_V_per_A,
                            "design_ki_V_per_A_s": d.design_ki_V_per_A_s, "rms_by_delay_V": list(d.rms_by_delay_V)}
        return _json_ready(out)


def _json_ready(value):
    """The same structure, lists for tuples, with NaN and ±inf as None (``finite_or_none``)."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return finite_or_none(value)
    return value


# ---- calibrate ----------------------------------------------------------------------------------

def _check_fit(fit: Sequence[str] | None, fixed: Mapping[str, float] | None,
               recording: Recording) -> tuple[tuple[str, ...], dict[str, float], list[str]]:
    """The names to fit and the values to hold, checked; notes for the report."""
    notes = []
    explicit = fit is not None
    if isinstance(fit, str):
        raise ValueError(f"fit = {fit!r}: must be a sequence of names, e.g. ('km', 'inductance_H')")
    names = tuple(DEFAULT_FIT if fit is None else fit)
    unknown = [n for n in names if n not in QUANTITIES]
    if unknown:
        raise ValueError(f"fit: unknown constant(s) {unknown}; allowed: {', '.join(QUANTITIES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"fit = {list(names)}: a name appears twice")
    if "km" in names and "mass_kg" in names:
        raise ValueError("fit: km and mass_kg together cannot be identified: the motion depends on K_m/M only "
                         "(and the equilibrium current on √(2·M·g/K_m)); fit one and fix the other "
                         "(weigh the ball: fixed={'mass_kg': ...})")
    fixed = dict(fixed or {})
    for name, value in fixed.items():
        if name not in QUANTITIES or name == "delay_ms":
            allowed = ", ".join(n for n in QUANTITIES if n != "delay_ms")
            raise ValueError(f"fixed: {name!r} cannot be held; allowed: {allowed}")
        if name in names:
            raise ValueError(f"fixed: {name!r} is also in fit; a constant is either fitted or held")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"fixed[{name!r}] = {value!r}: must be a finite number [{QUANTITIES[name][0]}]")
    if "delay_ms" in names and recording.current_cmd_A is None:
        if explicit:
            raise RecordingError(f"{Path(recording.source).name}: fit asks for delay_ms, but the recording has no "
                                 "current_cmd_A column: the delay is observable only with the current command")
        names = tuple(n for n in names if n != "delay_ms")
        notes.append("delay_ms not fitted: the recording has no current_cmd_A column, so the delay between the "
                     "current command and the current loop is not observable.")
    return names, fixed, notes


def _progress(enabled: bool, total: int):
    """A tqdm bar on stderr, shown only on a terminal."""
    from tqdm import tqdm

    return tqdm(total=total, desc="calibrate", unit="stage", file=sys.stderr, leave=False,
                disable=not (enabled and sys.stderr.isatty()))


def calibrate(recording: Recording, fit: Sequence[str] | None = None, fixed: Mapping[str, float] | None = None, *,
              window_s: float = DEFAULT_WINDOW_S, holdout_fraction: float = 0.2, max_windows: int | None = None,
              progress: bool = True, nthread: int | None = None) -> Calibration:
    """Fit the twin's constants to ``recording`` by multiple shooting (module docstring).

    Parameters
    ----------
    recording : from ``load_recording``.
    fit : names from ``QUANTITIES`` (default ``DEFAULT_FIT``: all but ``mass_kg``).
    fixed : values to hold instead of the model's, in ``QUANTITIES`` units (a weighed ball:
        ``{"mass_kg": 0.0712}``).
    window_s : the shooting windows' length [s].
    holdout_fraction : the last part of the recording, kept out of the fit for validation.
    max_windows : at most this many windows (evenly spread) in the fit (None: all).
    progress : a progress bar on stderr, when it is a terminal.
    nthread : rollout threads (None: the cores this process may use, at most 8).
    """
    started = time.perf_counter()
    names, fixed, notes = _check_fit(fit, fixed, recording)
    length, n_fit, estimate = _check_split(recording, window_s, holdout_fraction)
    nominal = nominal_constants()
    held_constants = nominal.replace(**fixed)  # the model's, with the user's values where given
    constants_fitted = tuple(name for name in names if name != "delay_ms")
    with _progress(progress, 5 + ("delay_ms" in names)) as bar:
        delay = None
        if "delay_ms" in names:
            bar.set_description("calibrate: delay")
            delay = fit_delay(recording)
            bar.update()
        bar.set_description("calibrate: seeds")
        windows = make_windows(recording, 0, n_fit, length, max_windows)
        if not windows.airborne.any():
            raise RecordingError(f"{Path(recording.source).name}: the ball is airborne in none of the "
                                 f"{window_s * 1e3:g} ms windows of the fitted part: there is no motion to identify "
                                 "(is it levitating?)")
        start = seed_constants(recording, windows, constants_fitted, held_constants)
        params = nominal_params()
        post = resting_samples(recording, start.km, start.mass_kg, params.gravity_m_s2)
        if post.size == 0 and set(SENSOR_NAMES) & set(constants_fitted):
            notes.append("No samples with the ball resting on the post: the sensor's offset and gain are then "
                         "separated from K_m by the motion alone, which the correlations show to be weak. Record "
                         "from the post, or hold the offset (fixed).")
        bar.update()
        evaluations = [0]

        def count(cost: float) -> None:
            evaluations[0] += 1
            bar.set_postfix(evaluations=evaluations[0], cost=f"{cost:.4g}", refresh=False)

        with TwinBatch(recording, windows, nthread) as batch:
            problem = _Shooting(recording, batch, constants_fitted, held_constants, 1e-5, 2e-3, post)
            bar.set_description(f"calibrate: fit, {len(windows)} windows")
            z, _ = _solve(problem, problem.guess(start), count)
            bar.update()
            bar.set_description("calibrate: reweighted fit")
            problem.sigma = problem.channel_rms(z)  # whiten each channel by its residual
            z, result = _solve(problem, z, count)
            problem.sigma = problem.channel_rms(z)
            if result is not None and result.status <= 0:
                notes.append(f"The fit stopped at its evaluation limit ({result.nfev}) before converging.")
            bar.update()
            bar.set_description("calibrate: uncertainty")
            uncertainty = _uncertainty(problem, z)
            confound = _confound(problem, z, constants_fitted)
            residual_time, residual_gap, residual_current = _residual_series(problem, z)
            rollouts = batch.rollouts
            bar.update()
        calibrated = problem.constants(z[:problem.p])
        bar.set_description("calibrate: validation")
        validation, validation_rollouts = _validate(recording, calibrated, held_constants, n_fit, length,
                                                    estimate, problem.sigma, nthread)
        bar.update()
    values = calibrated.as_dict() | {"delay_ms": delay.delay_ms if delay is not None else 0.0}
    return Calibration(
        values=values, nominal=nominal.as_dict() | {"delay_ms": 0.0}, fitted=names,
        held=_held_reasons(names, fixed, recording), ci95=uncertainty["ci95"], std=uncertainty["std"],
        correlation=uncertainty["correlation"], confound=confound, delay=delay,
        validation=validation, sigma_gap_m=problem.sigma[0], sigma_current_A=problem.sigma[1],
        noise_variance_ratio=uncertainty["s2"], degrees_of_freedom=uncertainty["dof"], windows=len(windows),
        airborne_windows=int(windows.airborne.sum()), window_s=length / recording.rate_hz,
        resting_samples=int(post.size), fit_end_s=n_fit / recording.rate_hz, holdout_fraction=holdout_fraction,
        recording=recording.source, columns=recording.columns, rate_hz=recording.rate_hz,
        duration_s=recording.duration_s, samples=len(recording),
        evaluations=evaluations[0], rollouts=rollouts + validation_rollouts,
        wall_time_s=time.perf_counter() - started, notes=tuple(notes),
        residual_time_s=residual_time, residual_gap_m=residual_gap, residual_current_A=residual_current)


def _check_split(recording: Recording, window_s: float, holdout_fraction: float) -> tuple[int, int, int]:
    """(window length, samples fitted, samples of a held-out window's state estimate), checked."""
    if not (isinstance(holdout_fraction, (int, float)) and 0 < holdout_fraction < 0.9):
        raise ValueError(f"holdout_fraction = {holdout_fraction!r}: must be in (0, 0.9)")
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s)):
        raise ValueError(f"window_s = {window_s!r}: must be a number of seconds")
    length = int(round(window_s * recording.rate_hz))
    estimate = int(round(ESTIMATE_S * recording.rate_hz))
    if length <= estimate + 2:
        raise ValueError(f"window_s = {window_s!r} s: must be longer than the {ESTIMATE_S * 1e3:g} ms a held-out "
                         f"window's state is estimated from, by at least 3 samples")
    n_fit = int(round(len(recording) * (1 - holdout_fraction)))
    if len(recording) - n_fit < length:
        raise RecordingError(f"{Path(recording.source).name}: the held-out part "
                             f"({(len(recording) - n_fit) / recording.rate_hz:.3g} s) must hold at least one "
                             f"{window_s * 1e3:g} ms window")
    return length, n_fit, estimate


def seed_constants(recording: Recording, windows: Windows, fitted: Sequence[str], held: Constants) -> Constants:
    """Where the fit starts: R_c, L_c from ``coil_seed``; K_m (or M) from the mean force balance
    over the airborne windows, the gap read through the held sensor; the rest as held."""
    params = nominal_params()
    start = held
    if {"coil_resistance_ohm", "inductance_H"} & set(fitted):
        resistance, inductance = coil_seed(recording, params.sense_resistance_ohm)
        seeds = {"coil_resistance_ohm": resistance, "inductance_H": inductance}
        start = start.replace(**{k: v for k, v in seeds.items() if k in fitted})
    airborne = windows.indices()[windows.airborne].ravel()
    gap = held.true_gap_m(recording.gap_meas_m[airborne])
    km = force_balance_km(gap, recording.current_A[airborne], start.mass_kg, params.gravity_m_s2)
    if "km" in fitted:
        start = start.replace(km=km)
    elif "mass_kg" in fitted:
        start = start.replace(mass_kg=start.mass_kg * start.km / km)  # the same K_m/M
    return start


def _held_reasons(names: Sequence[str], fixed: Mapping[str, float], recording: Recording) -> dict[str, str]:
    """Why each quantity not fitted has the value it has."""
    held = {}
    for name in QUANTITIES:
        if name in names:
            continue
        if name in fixed:
            held[name] = "held at the value given (fixed)"
        elif name in ("mass_kg", "km") and ({"km", "mass_kg"} & set(names)):
            held[name] = "held at the model's value: the motion depends on K_m/M only (weigh the ball to set M)"
        elif name == "delay_ms":
            held[name] = "not fitted" + (": no current_cmd_A in the recording" if recording.current_cmd_A is None
                                         else "")
        else:
            held[name] = "held at the model's value (not in fit)"
    return held


def _uncertainty(problem: _Shooting, z: np.ndarray) -> dict:
    """Covariance s²·S⁻¹ of the constants (S the marginal information), 95 % half-widths in
    ``QUANTITIES`` units by the delta method, and the correlation matrix."""
    r = problem.residual(z)
    dof = r.size - z.size
    s2 = float(r @ r) / dof
    names = problem.names
    if not names:
        return {"ci95": {}, "std": {}, "correlation": np.empty((0, 0)), "s2": s2, "dof": dof}
    information = problem.marginal_information(z)
    covariance = s2 * np.linalg.pinv(information)
    sd = np.sqrt(np.diag(covariance))
    t = float(scipy.stats.t.ppf(0.975, dof))
    constants = problem.constants(z[:problem.p])
    std = {}
    for name, s in zip(names, sd):
        value = getattr(constants, name)
        std[name] = float(s) if name == "sensor_offset_mm" else float(value * s)  # θ = ln c: σ_c = c·σ_θ
    return {"ci95": {k: t * v for k, v in std.items()}, "std": std,
            "correlation": covariance / np.outer(sd, sd), "s2": s2, "dof": dof}


def _confound(problem: _Shooting, z: np.ndarray, fitted: Sequence[str]) -> dict | None:
    """What the data say of K_m and M together: the information S on the fitted constants and
    the one held, at the optimum.  Its weakest direction (the eigenvector of its smallest
    eigenvalue, in ln K_m and ln M) and the correlation S⁻¹ gives them; S is singular in
    exact arithmetic, so S⁻¹ is taken by eigen-decomposition with every eigenvalue kept
    (floored at ε²·λ_max): its weak direction then dominates, as it would with any prior."""
    if "km" in fitted:
        partner, name = "mass_kg", "km"
    elif "mass_kg" in fitted:
        partner, name = "km", "mass_kg"
    else:
        return None
    columns = tuple(fitted) + (partner,)
    eigenvalues, vectors = np.linalg.eigh(problem.marginal_information(z, columns))
    floored = np.maximum(eigenvalues, np.finfo(float).eps ** 2 * eigenvalues[-1])
    covariance = (vectors / floored) @ vectors.T
    i, j = columns.index("km"), columns.index("mass_kg")
    correlation = covariance[i, j] / math.sqrt(covariance[i, i] * covariance[j, j])
    weakest = vectors[:, 0] * np.sign(vectors[i, 0] or 1.0)
    with np.errstate(over="ignore", divide="ignore"):  # a singular S is the point: its condition is inf
        condition = float(eigenvalues[-1] / eigenvalues[0]) if eigenvalues[0] > 0 else math.inf
    constants = problem.constants(z[:problem.p])
    return {"pair": f"{name}, {partner}", "correlation": float(np.clip(correlation, -1, 1)),
            "condition_number": condition, "weakest_direction_ln_km": float(weakest[i]),
            "weakest_direction_ln_mass": float(weakest[j]), "ratio_km_per_kg": constants.km / constants.mass_kg}


def _residual_series(problem: _Shooting, z: np.ndarray):
    """Time, gap and current residuals of the fitted windows, in time order (NaN where the gap
    is not fitted)."""
    gap_meas, _, current = problem.predict(z)
    index = problem.index
    t = problem.recording.time_s[index].ravel()
    gap = np.full(index.shape, np.nan)
    gap[problem.air] = gap_meas - problem.measured_gap
    order = np.argsort(t, kind="stable")
    return t[order], gap.ravel()[order], (current - problem.measured_current).ravel()[order]


@dataclass(frozen=True)
class HeldOutPrediction:
    """One set of constants on the held-out windows: x̂_meas [m] and Î [A] (windows × samples),
    the first ``estimate`` samples of each the state estimate's, and the NRMSE of the rest."""

    windows: Windows
    estimate: int
    gap_meas_m: np.ndarray
    current_A: np.ndarray
    nrmse_gap: float
    nrmse_current: float
    rollouts: int


def nrmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """NRMSE = ‖y − ŷ‖/‖y − ȳ‖ (NaN for no samples)."""
    if predicted.size == 0:
        return math.nan
    return float(np.linalg.norm(predicted - measured) / np.linalg.norm(measured - measured.mean()))


def predict_held_out(recording: Recording, constants: Constants, first: int, length: int, estimate: int,
                     sigma: tuple[float, float], nthread: int | None = None) -> HeldOutPrediction:
    """Windows of ``length`` samples from sample ``first`` on: each window's state estimated from
    its first ``estimate`` samples with ``constants`` held, then the rest predicted by the twin."""
    windows = make_windows(recording, first, len(recording), length)
    head = Windows(windows.start, estimate, windows.airborne)
    with TwinBatch(recording, head, nthread) as batch:
        problem = _Shooting(recording, batch, (), constants, *sigma)
        states = problem.initial_states(problem.solve_states(problem.guess(constants)))
        rollouts = batch.rollouts
    with TwinBatch(recording, windows, nthread) as batch:
        gap, current = batch.run(constants.plant(), *states)
        rollouts += batch.rollouts
    gap_meas = constants.measured_gap_m(gap)
    index, air = windows.indices(), windows.airborne
    horizon = slice(estimate, length)
    return HeldOutPrediction(
        windows=windows, estimate=estimate, gap_meas_m=gap_meas, current_A=current,
        nrmse_gap=nrmse(gap_meas[air][:, horizon], recording.gap_meas_m[index][air][:, horizon]),
        nrmse_current=nrmse(current[:, horizon], recording.current_A[index][:, horizon]), rollouts=rollouts)


def _validate(recording: Recording, fitted: Constants, nominal: Constants, first: int, length: int,
              estimate: int, sigma: tuple[float, float], nthread: int | None) -> tuple[Validation, int]:
    """The held-out score of the calibrated constants, and of the nominal ones for comparison."""
    calibrated = predict_held_out(recording, fitted, first, length, estimate, sigma, nthread)
    reference = predict_held_out(recording, nominal, first, length, estimate, sigma, nthread)
    index, air = calibrated.windows.indices(), calibrated.windows.airborne
    validation = Validation(
        start_s=first / recording.rate_hz, end_s=len(recording) / recording.rate_hz, windows=len(calibrated.windows),
        estimate_s=estimate / recording.rate_hz, horizon_s=(length - estimate) / recording.rate_hz,
        nrmse_gap=calibrated.nrmse_gap, nrmse_current=calibrated.nrmse_current,
        nominal_nrmse_gap=reference.nrmse_gap, nominal_nrmse_current=reference.nrmse_current,
        time_s=recording.time_s[index],
        measured_gap_mm=np.where(air[:, None], recording.gap_meas_m[index], np.nan) * 1e3,
        predicted_gap_mm=np.where(air[:, None], calibrated.gap_meas_m, np.nan) * 1e3,
        measured_current_A=recording.current_A[index], predicted_current_A=calibrated.current_A)
    return validation, calibrated.rollouts + reference.rollouts


# ---- outputs ------------------------------------------------------------------------------------

#: Files ``write_calibration`` writes.
OUTPUT_FILES = ("results.md", "calibration.json", "calibrated.toml", "residuals.png", "validation.png",
                "delay.png")


def write_calibration(calibration: Calibration, out_dir: Path | str) -> list[Path]:
    """results.md, calibration.json, calibrated.toml and the figures, all or none.

    Everything is rendered first and written to a staging directory beside ``out_dir``; only
    then are the files renamed into ``out_dir`` (each rename atomic), so an error leaves
    ``out_dir`` as it was.  Returns the paths written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir}: exists and is not a directory")
    texts = {"results.md": results_markdown(calibration), "calibrated.toml": calibrated_toml(calibration)}
    figures = {"residuals.png": residual_figure(calibration), "validation.png": validation_figure(calibration)}
    if calibration.delay is not None:
        figures["delay.png"] = delay_figure(calibration)
    created = [parent for parent in reversed(out_dir.absolute().parents) if not parent.exists()]
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        for name, text in texts.items():
            write_text_atomic(staging / name, text)
        write_json_atomic(staging / "calibration.json", calibration.summary())
        for name, figure in figures.items():
            save_figure_atomic(figure, staging / name, dpi=110)
        out_dir.mkdir(exist_ok=True)
        written = []
        for path in sorted(staging.iterdir()):
            os.replace(path, out_dir / path.name)
            written.append(out_dir / path.name)
        return written
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for parent in reversed(created):  # the directories made for the outputs, innermost first
            try:
                parent.rmdir()
            except OSError:
                break
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def calibrate_command(recording_path: Path | str, out_dir: Path | str, fit: Sequence[str] | None = None,
                      column_map: Mapping[str, str | int] | None = None, rate_hz: float | None = None,
                      progress: bool = True, *, fixed: Mapping[str, float] | None = None,
                      mat_variable: str | None = None, window_s: float = DEFAULT_WINDOW_S) -> Calibration:
    """``maglev calibrate RECORDING``: load, calibrate, write ``out_dir`` (nothing on error)."""
    recording = load_recording(recording_path, column_map, rate_hz, mat_variable=mat_variable)
    calibration = calibrate(recording, fit, fixed, window_s=window_s, progress=progress)
    write_calibration(calibration, out_dir)
    return calibration


# -- calibrated.toml

#: How a value is written in calibrated.toml and results.md.
def _number(value: float) -> str:
    return repr(float(value))


def calibrated_toml(calibration: Calibration) -> str:
    """Flat keys the run configuration takes: the fitted constants, and those held at a value
    other than the model's (the fit depends on them); comments say where they came from."""
    c = calibration
    lines = [f"# Constants of the MAGLEV twin calibrated by maglev calibrate from {Path(c.recording).name}",
             f"# ({c.duration_s:.3f} s at {c.rate_hz:g} Hz) on {datetime.date.today().isoformat()}; fitted: "
             f"{', '.join(c.fitted) or 'nothing'}.",
             "# Use: maglev run SCENARIO --config calibrated.toml.  Each value is followed by its unit and",
             "# its 95 % confidence half-width; see results.md beside this file."]
    keys = []
    for name in QUANTITIES:
        if name in c.fitted:
            keys.append(name)
        elif name in c.held and c.held[name].startswith("held at the value given"):
            keys.append(name)
    for name, why in c.held.items():
        if name not in keys:
            value = c.values.get(name, c.nominal.get(name))
            lines.append(f"# {name} = {_format(value)} {QUANTITIES[name][0]} not written: {why}.")
    lines.append("")
    for name in keys:
        unit = QUANTITIES[name][0]
        if name == "delay_ms":
            note = f"{unit}, {c.delay.samples} sample(s) at {c.rate_hz:g} Hz (resolution one sample)"
        elif name in c.fitted:
            note = f"{unit}, ±{_format(c.ci95[name])}"
        else:
            note = f"{unit}, held (not fitted)"
        lines.append(f"{name} = {_number(c.values[name])}  # {note}")
    return "\n".join(lines) + "\n"


def _format(value: float, digits: int = 5) -> str:
    return f"{value:.{digits}g}"


# -- results.md

def _interval_and_change(c: Calibration, key: str) -> tuple[str, str]:
    """A fitted value's 95 % half-width and its change from the nominal, as text with units."""
    value, nominal = c.values[key], c.nominal[key]
    if key == "delay_ms":
        return f"resolution {1e3 / c.rate_hz:g} ms (one sample)", f"{value - nominal:+g} ms"
    if key == "sensor_offset_mm":
        return f"{c.ci95[key]:.2g} mm", f"{value - nominal:+.4f} mm"
    ci = c.ci95[key]
    return f"{_format(ci, 3)} {QUANTITIES[key][0]} ({ci / value * 100:.3f} %)", f"{(value / nominal - 1) * 100:+.3f} %"


def results_markdown(calibration: Calibration) -> str:
    """The report: every number with its unit."""
    c = calibration
    sensor = SensorParams()
    adc_gap_um = sensor.readout_m_per_V * sensor.lsb_V / math.sqrt(12) * 1e6
    adc_current_mA = sensor.lsb_V / nominal_params().sense_resistance_ohm / math.sqrt(12) * 1e3
    name = Path(c.recording).name
    out = [f"# Calibration of the twin to `{name}`", "",
           f"Recording: {c.duration_s:.3f} s at {c.rate_hz:g} Hz ({c.samples} samples).  Fitted: the first "
           f"{c.fit_end_s:.3f} s, in {c.windows} windows of {c.window_s * 1e3:g} ms ({c.airborne_windows} with the "
           f"ball airborne; the others give their current only) and {c.resting_samples} samples with the ball "
           f"resting on the post.  Held out: {c.validation.start_s:.3f}–{c.validation.end_s:.3f} s.  "
           f"{c.evaluations} evaluations, {c.rollouts} batched rollouts of the twin, {c.wall_time_s:.1f} s.  "
           f"Columns read: {', '.join(c.columns) or 'given in memory'}.", "",
           "Method: multiple shooting on the twin itself (`models/maglev.xml` and its plugin, stepped by "
           "`mujoco.rollout`), each window started from its own estimated state, constants by "
           "`scipy.optimize.least_squares` with the windows' states projected out; see `docs/calibration.md`.", "",
           "## Constants", "",
           "| constant | unit | nominal | calibrated | 95 % interval (±) | change from nominal |",
           "|---|---|---|---|---|---|"]
    for key in QUANTITIES:
        unit, what = QUANTITIES[key]
        value, nominal = c.values[key], c.nominal[key]
        if key in c.fitted:
            interval, change = _interval_and_change(c, key)
            out.append(f"| {what} `{key}` | {unit} | {_format(nominal)} | **{_format(value, 6)}** | {interval} "
                       f"| {change} |")
        else:
            out.append(f"| {what} `{key}` | {unit} | {_format(nominal)} | {_format(value, 6)} (held) | — "
                       f"| {c.held[key]} |")
    out += ["", "The intervals are ±t₀.₉₇₅·σ from covariance = s²·(JᵀJ)⁻¹ at the optimum, the windows' initial "
            f"states eliminated; s² = {c.noise_variance_ratio:.3f} (whitened residuals), {c.degrees_of_freedom} "
            "degrees of freedom.  They assume white residuals and a right model; they are not a bound on "
            "model error.", ""]
    if c.fitted_constants:
        out += ["## Correlations of the fitted constants", "",
                "| | " + " | ".join(f"`{k}`" for k in c.fitted_constants) + " |",
                "|---|" + "---|" * len(c.fitted_constants)]
        for i, key in enumerate(c.fitted_constants):
            row = " | ".join(f"{c.correlation[i, j]:+.3f}" for j in range(len(c.fitted_constants)))
            out.append(f"| `{key}` | {row} |")
        out.append("")
    out += ["## What the data can separate", ""]
    if c.confound is not None:
        conf = c.confound
        held_name = "mass_kg" if "km" in c.fitted else "km"
        out.append(f"- **K_m and M**: with both free, their estimates would be correlated {conf['correlation']:+.6f} "
                   f"(condition number of the information {conf['condition_number']:.2g}; its weakest direction is "
                   f"δln K_m = {conf['weakest_direction_ln_km']:+.3f}, δln M = {conf['weakest_direction_ln_mass']:+.3f}, "
                   "a change the data cannot see): the motion depends on "
                   f"K_m/M only, identified here as {conf['ratio_km_per_kg']:.6g} N·m²/(A²·kg).  The fit holds "
                   f"`{held_name}` at {_format(c.values[held_name])} {QUANTITIES[held_name][0]}; a ball 1 % heavier "
                   "means a K_m 1 % larger.")
    pairs = []
    names = c.fitted_constants
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            pairs.append((abs(c.correlation[i, j]), names[i], names[j], c.correlation[i, j]))
    for value, a, b, signed in sorted(pairs, reverse=True)[:3]:
        if value > 0.3:
            out.append(f"- `{a}` and `{b}`: correlation {signed:+.3f}.")
    if c.resting_samples:
        out.append(f"- The sensor's offset is pinned by the {c.resting_samples} samples with the ball resting on the "
                   "post (x_b = T_b there); its gain, and K_m, by the motion over the range of gaps flown.")
    out.append("- The delay acts ahead of the recorded voltage, so it is found from the current loop alone and is "
               "independent of the plant's constants.")
    out += [f"- {note}" for note in c.notes]
    out.append("")
    if c.delay is not None:
        d = c.delay
        out += ["## Transport delay on the current command", "",
                f"{d.samples} sample(s) = {d.delay_ms:g} ms (resolution one sample, {1e3 / c.rate_hz:g} ms).  The PI "
                f"law ΔV[k] = K_p·Δe[k] + K_i·T·e[k−1] leaves {d.rms_V:.3g} V RMS at this delay and "
                f"{d.next_best_ratio:.3g} times that at the next best ({d.used_samples} samples inside the rail).  "
                f"Fitted K_p = {d.kp_V_per_A:.5g} V/A and K_i = {d.ki_V_per_A_s:.5g} V/(A·s), against the "
                f"design's {d.design_kp_V_per_A:.5g} V/A and {d.design_ki_V_per_A_s:.5g} V/(A·s) (`delay.png`).", ""]
    v = c.validation
    out += ["## Validation on the held-out segment", "",
            f"{v.windows} windows from {v.start_s:.3f} s to {v.end_s:.3f} s: each window's state is estimated from "
            f"its first {v.estimate_s * 1e3:g} ms, then the next {v.horizon_s * 1e3:g} ms are predicted.  "
            "NRMSE = ‖y − ŷ‖/‖y − ȳ‖ (0 is perfect; 1 is no better than the mean):", "",
            "| model | gap NRMSE | current NRMSE |", "|---|---|---|",
            f"| calibrated | {v.nrmse_gap:.4f} | {v.nrmse_current:.4f} |",
            f"| nominal (`models/maglev.xml`, Quanser's sensor) | {v.nominal_nrmse_gap:.4f} "
            f"| {v.nominal_nrmse_current:.4f} |",
            "", "`validation.png` shows the predictions.", "",
            "## Residuals", "",
            f"RMS over the fitted windows: gap {c.sigma_gap_m * 1e6:.3f} µm, current {c.sigma_current_A * 1e3:.4f} mA "
            f"(the 12-bit ADC's quantisation alone gives {adc_gap_um:.2f} µm and {adc_current_mA:.3f} mA).  "
            "`residuals.png` shows them against time.", "",
            "## Use", "", "```sh", "maglev run servo --config calibrated.toml", "```", ""]
    return "\n".join(out)


# -- figures

def _figure(rows: int, height: float):
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9, height))
    return figure, figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def residual_figure(calibration: Calibration):
    """Gap residual [µm] and current residual [mA] of the fitted windows against time [s]."""
    c = calibration
    figure, (gap, current) = _figure(2, 6)
    gap.plot(c.residual_time_s, c.residual_gap_m * 1e6, ".", ms=1.5, color="C0")
    gap.set_ylabel("gap residual x̂_meas − x_meas [µm]")
    gap.set_title(f"Residuals of the calibrated twin, {Path(c.recording).name} "
                  f"(RMS {c.sigma_gap_m * 1e6:.2f} µm, {c.sigma_current_A * 1e3:.3f} mA)")
    current.plot(c.residual_time_s, c.residual_current_A * 1e3, ".", ms=1.5, color="C1")
    current.set_ylabel("current residual Î − I_meas [mA]")
    current.set_xlabel("time t [s]")
    for ax in (gap, current):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    return figure


def validation_figure(calibration: Calibration):
    """Held-out windows: measured and predicted gap [mm] and current [A] against time [s]."""
    v = calibration.validation
    figure, (gap, current) = _figure(2, 6)
    estimate = int(round(v.estimate_s * calibration.rate_hz))
    for w in range(v.windows):
        t = v.time_s[w]
        gap.plot(t, v.measured_gap_mm[w], color="0.6", lw=0.8, label="measured" if w == 0 else None)
        gap.plot(t[estimate:], v.predicted_gap_mm[w, estimate:], color="C0", lw=1.0,
                 label="predicted (calibrated)" if w == 0 else None)
        current.plot(t, v.measured_current_A[w], color="0.6", lw=0.8)
        current.plot(t[estimate:], v.predicted_current_A[w, estimate:], color="C1", lw=1.0)
    gap.set_ylabel("measured gap x_meas [mm]")
    gap.invert_yaxis()
    gap.legend(loc="best", fontsize=8)
    gap.set_title(f"Held-out prediction: state from {v.estimate_s * 1e3:g} ms, then {v.horizon_s * 1e3:g} ms ahead "
                  f"(NRMSE gap {v.nrmse_gap:.3f}, current {v.nrmse_current:.3f})")
    current.set_ylabel("coil current I [A]")
    current.set_xlabel("time t [s]")
    for ax in (gap, current):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    return figure


def delay_figure(calibration: Calibration):
    """RMS residual of the current loop's law [V] against the delay tried [ms]."""
    d, rate = calibration.delay, calibration.rate_hz
    figure, (ax,) = _figure(1, 3.5)
    delays_ms = np.arange(len(d.rms_by_delay_V)) * 1e3 / rate
    ax.semilogy(delays_ms, d.rms_by_delay_V, "o-", ms=3)
    ax.semilogy([d.delay_ms], [d.rms_V], "o", color="C3", label=f"fitted: {d.delay_ms:g} ms")
    ax.set_xlabel("transport delay on the current command [ms]")
    ax.set_ylabel("RMS residual of ΔV [V]")
    ax.set_title("The PI current loop's law against the delay tried")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    figure.tight_layout()
    return figure
