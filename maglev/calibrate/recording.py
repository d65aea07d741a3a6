"""A rig's recorded run: read from CSV or QUARC's ``.mat`` layout, checked, in SI units.

A recording holds the measured gap x_meas (or the sensor's volts, read as the rig's software
does, x_meas = T_b − K_r·V_sensor), the measured coil current, the amplifier voltage and,
where recorded, the reference and the current command (``COLUMNS``).  ``load_recording``
refuses, with a ``RecordingError`` naming the column, row and value, a file with a column
missing or not finite, time that does not increase uniformly (within ``PERIOD_TOLERANCE``),
a rate the twin does not run at (a whole number of physics steps a sample), or less than
``MIN_DURATION_S`` of data.

A CSV's delimiter (comma, semicolon, tab) and decimal separator (a point, or a European
spreadsheet's comma under semicolons or tabs) are detected from its header and first rows, and
its numbers parsed by NumPy in one pass (a 100 MB file in seconds, in about its own size of
memory); a cell that is not a number is then found and named by its line.  A missing column is
refused listing the file's columns and the ``--column`` that maps one.
"""

from __future__ import annotations

import codecs
import csv
import io
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from maglev.calibrate.plausibility import (
    column_refusal,
    current_problem,
    gap_problem,
    obeys_coil_law,
    period_refusal,
    reads_as_the_gap,
    reference_swap_refusal,
    swap_refusal,
    voltage_problem,
)
from maglev.request import FieldError, literal, real_number
from maglev.sim.errors import ConfigError
from maglev.sim.fields import nominal_params, physics_step_s
from maglev.twin.sensor import SensorParams

#: The shortest recording calibrate accepts [s] (fit and held-out part together).
MIN_DURATION_S = 2.0
#: Tolerance on the sample period: every step within this fraction of the median.
PERIOD_TOLERANCE = 0.01


class RecordingError(ConfigError):
    """A recording calibrate cannot use; the message names the column, row and value."""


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
    ``voltage_V`` the amplifier's.  ``columns`` are the columns read, each as ``ours ← the
    file's`` where the names differ (a twin's trace: ``current_A ← current_meas_A``, the current
    as its ADC read it, not the true one it logs beside).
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


def load_recording(
    path: Path | str,
    column_map: Mapping[str, str | int] | None = None,
    expected_rate_hz: float | str | None = None,
    *,
    mat_variable: str | None = None,
) -> Recording:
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

    Raises ``RecordingError`` naming the column, row or value for a missing column, a
    non-numeric or non-finite value, time that does not increase, a sample rate that is not
    uniform, not the expected one or not one the twin runs at, and a recording too short to
    identify anything; a ``FieldError`` of ``column_map``'s entry for a map that cannot be
    honoured (not our column, a file column the file lacks, a row beyond the matrix).
    """
    rate_hz = None if expected_rate_hz is None else check_rate(expected_rate_hz)
    path = Path(path)
    if path.is_dir():
        raise RecordingError(f"{path}: a directory, not a recording: give its CSV or .mat file (a run's trace.csv)")
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    mapping, scales = check_column_map(column_map)
    suffix = path.suffix.lower()
    if suffix == ".mat":
        raw, where = _read_mat(path, mapping, mat_variable)
    elif suffix in (".csv", ".txt"):
        if mat_variable is not None:  # it would be ignored: a CSV has no variables
            raise FieldError("mat_variable", "names a .mat file's matrix; this recording is a CSV", mat_variable)
        raw, where = _read_csv(path, mapping)
    else:
        raise RecordingError(f"{path}: unknown format {path.suffix!r}; calibrate reads .csv and .mat (QUARC)")
    for name, scale in scales.items():
        if name in raw:
            raw[name] = raw[name] * scale
    return _build_recording(path, raw, where, rate_hz)


def parse_source(key: str, value: str | int, field: str = "column_map") -> tuple[str | int, float]:
    """A column map's value: the file's column (a name, or a .mat row number) and the scale to
    our column's unit, written ``SOURCE*SCALE`` (``I_mA*0.001``: the file's I_mA in mA); else a
    FieldError of ``field``'s entry ``key``."""
    if isinstance(value, bool) or not isinstance(value, (str, int)) or value == "":
        raise FieldError(field, "must be a column name (CSV) or a row number (.mat)", value, key=key)
    if isinstance(value, int):
        return value, 1.0
    source, star, factor = value.rpartition("*")
    if not star:
        return value.strip(), 1.0
    try:
        scale = float(factor)
    except ValueError:
        detail = f"{factor!r} after '*' is not a number (SOURCE*SCALE, e.g. I_mA*0.001)"
        raise FieldError(field, literal(detail), value, key=key) from None
    if not (math.isfinite(scale) and scale != 0) or not source.strip():
        raise FieldError(field, "SOURCE*SCALE needs a column and a finite, non-zero scale", value, key=key)
    return source.strip(), scale


def check_column_map(
    column_map: Mapping[str, str | int] | None, field: str = "column_map"
) -> tuple[dict[str, str | int], dict[str, float]]:
    """A column map (our column → the file's, ``SOURCE*SCALE``) checked for its shape: our
    columns only, each a column name or row number, no file column twice.  The sources and
    the scales (those ≠ 1); a FieldError of ``field`` otherwise (``columns`` in the front ends)."""
    if column_map is None:
        return {}, {}
    if not isinstance(column_map, Mapping):
        raise FieldError(field, "must be a mapping of our columns to the file's", column_map)
    out: dict[str, str | int] = {}
    scales: dict[str, float] = {}
    for key, value in column_map.items():
        if key not in COLUMNS:
            raise FieldError(field, f"not a recording column; allowed: {', '.join(COLUMNS)}", key=str(key))
        source, scale = parse_source(key, value, field)
        out[key] = source
        if scale != 1.0:
            scales[key] = scale
    targets = list(out.values())
    for key, value in out.items():
        if targets.count(value) > 1:
            others = [k for k, v in out.items() if v == value and k != key]
            raise FieldError(field, f"the same file column as {', '.join(others)}", value, key=key)
    return out, scales


#: The delimiters a CSV may use, and the decimal separators (a comma only under another delimiter).
DELIMITERS = (",", ";", "\t")


def _dialect(text: str) -> tuple[str, str]:
    """(delimiter, decimal separator) of a CSV text, from its header and first rows: the
    delimiter that splits the header into the most fields, the same number on the next rows; a
    decimal comma when the delimiter is not a comma and the rows' numbers hold commas."""
    lines = [line for line in text.splitlines()[:6] if line.strip()]
    if not lines:
        return ",", "."
    counts = {d: lines[0].count(d) for d in DELIMITERS}
    delimiter = max(DELIMITERS, key=lambda d: (counts[d], d == ","))
    decimal = "."
    if delimiter != "," and any(re.search(r"\d,\d", line) for line in lines[1:]):
        decimal = ","
    return delimiter, decimal


def _read_csv(path: Path, mapping: dict) -> tuple[dict[str, np.ndarray], dict]:
    """Columns by our names, from a CSV file with a header line; blank lines are skipped."""
    head = path.read_bytes()[:4]
    encoding = "utf-16" if head[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE) else "utf-8-sig"
    try:
        text = path.read_text(encoding=encoding)
    except UnicodeDecodeError as error:
        raise RecordingError(
            f"{path.name}: byte {error.start} ({error.object[error.start : error.start + 1]!r}) is not UTF-8 "
            "text: save the recording as UTF-8 (or UTF-16 with its byte-order mark) CSV"
        ) from None
    delimiter, decimal = _dialect(text)
    fast = _read_csv_fast(path, text, mapping, delimiter, decimal)
    if fast is not None:
        return fast
    if decimal == ",":
        text = text.replace(",", ".")
    try:
        reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
        lines = [(number, row) for number, row in enumerate(reader, start=1) if any(c.strip() for c in row)]
    except UnicodeDecodeError as error:
        raise RecordingError(
            f"{path.name}: byte {error.start} ({error.object[error.start : error.start + 1]!r}) is not UTF-8 "
            "text: save the recording as UTF-8 (or UTF-16 with its byte-order mark) CSV"
        ) from None
    except csv.Error as error:
        raise RecordingError(
            f"{path.name}: line {reader.line_num}: not CSV calibrate can read ({error}); "
            f"a field may hold at most {csv.field_size_limit()} characters"
        ) from None
    if not lines:
        raise RecordingError(f"{path.name}: empty file: a header line of column names is needed")
    header = [cell.strip() for cell in lines[0][1]]
    mapping = _check_header(path, header, mapping)
    body = lines[1:]
    numbers = np.array([number for number, _ in body], dtype=int)
    raw: dict[str, np.ndarray] = {}
    where: dict[str, Any] = {}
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
                raise RecordingError(
                    f"{path.name}: column {source!r}, line {number}: {cell!r} is not a number"
                ) from None
        raw[name] = values
        where[name] = (f"column {source!r}", "line", numbers)
    where[_HEADER] = header
    return raw, where


#: ``where``'s entry for the file's own column names (a CSV's header), for the messages.
_HEADER = "__header__"


def _check_header(path: Path, header: list[str], mapping: dict) -> dict:
    """The column map checked against the header (a twin's trace: its measured current)."""
    if TWIN_MEASURED_CURRENT in header and "current_A" not in mapping:
        mapping = mapping | {"current_A": TWIN_MEASURED_CURRENT}  # a twin trace: its current_A is the truth
    for key, value in mapping.items():
        if isinstance(value, int):
            raise FieldError("column_map", "a CSV column is given by its name, not a number", value, key=key)
        if value not in header:
            detail = f"{path.name} has no column {value!r}; it has: {', '.join(header)}"
            raise FieldError("column_map", literal(detail), value, key=key)
    return mapping


def _read_csv_fast(path: Path, text: str, mapping: dict, delimiter: str, decimal: str):
    """The columns in one NumPy pass, or None (blank lines, quotes, a row with more or fewer
    cells than the header, a cell that is not a number) for the line-by-line reader to name the
    problem."""
    newline = text.find("\n")
    header_line = text if newline < 0 else text[:newline]
    header = [cell.strip().strip('"') for cell in header_line.rstrip("\r").split(delimiter)]
    if not header_line.strip() or any('"' in cell for cell in header) or re.search(r"\n[ \t\r]*(\n|$)", text.rstrip()):
        return None
    mapping = _check_header(path, header, mapping)
    wanted = {name: header.index(mapping.get(name, name)) for name in COLUMNS if mapping.get(name, name) in header}
    if not wanted:
        return {_HEADER: header}, {_HEADER: header}
    body = text[newline + 1 :] if newline >= 0 else ""
    rows = body.count("\n") + (0 if body.endswith("\n") or not body else 1)
    if body.count(delimiter) != (len(header) - 1) * rows:  # a ragged row: the line-by-line reader names it
        return None
    if decimal == ",":
        body = body.replace(",", ".")
    if not rows:  # a header alone: no samples (the reader's count names it), not loadtxt's warning
        return None
    try:
        table = np.loadtxt(
            io.StringIO(body), delimiter=delimiter, usecols=sorted(set(wanted.values())), ndmin=2, dtype=float
        )
    except ValueError:
        return None
    if table.shape[1] != len(set(wanted.values())):
        return None
    position = {column: k for k, column in enumerate(sorted(set(wanted.values())))}
    numbers = np.arange(2, table.shape[0] + 2)
    raw = {name: np.ascontiguousarray(table[:, position[index]]) for name, index in wanted.items()}
    where: dict[str, Any] = {name: (f"column {header[index]!r}", "line", numbers) for name, index in wanted.items()}
    where[_HEADER] = header
    return raw, where


def _simulink(name: str, value: np.ndarray) -> np.ndarray | None:
    """A Simulink "To Workspace" structure with time (``s.time``, ``s.signals.values``, a row per
    sample) as QUARC's layout (time in row 1, a signal per row), or None if ``value`` is not one."""
    fields = value.dtype.names or ()
    if value.dtype.kind != "V" or "time" not in fields or "signals" not in fields or value.size != 1:
        return None
    try:
        time = np.asarray(value["time"].flat[0], dtype=float).ravel()
        signals = value["signals"].flat[0]
        values = np.asarray(signals["values"].flat[0], dtype=float)
    except (KeyError, ValueError, TypeError, IndexError):
        return None
    values = values.reshape(len(time), -1) if values.size % max(len(time), 1) == 0 else values
    if values.shape[0] != len(time):
        return None
    return np.vstack([time, values.T])


def _vectors(content: dict) -> tuple[str, np.ndarray] | None:
    """One vector per signal (time, gap, … each a variable of the same length), named as our
    columns are or as a lab's header would be, as QUARC's layout; None if the file is not that."""
    vectors = {
        k: np.asarray(v, dtype=float).ravel()
        for k, v in content.items()
        if not k.startswith("__")
        and isinstance(v, np.ndarray)
        and v.dtype.kind in "fiu"
        and min(v.shape, default=0) == 1
    }
    lengths = {len(v) for v in vectors.values()}
    if len(vectors) < 4 or len(lengths) != 1 or lengths.pop() < 2:
        return None
    by_ours: dict[str, str] = {}
    for ours in MAT_DEFAULT_ROWS:
        source = ours if ours in vectors else _likely(ours, list(vectors))
        if source is not None and source not in by_ours.values():
            by_ours[ours] = source
    if not {"time_s", "gap_meas_mm", "current_A", "voltage_V"} <= set(by_ours):
        return None
    rows = [vectors[by_ours[ours]] for ours in MAT_DEFAULT_ROWS if ours in by_ours]
    return "+".join(by_ours.values()), np.vstack(rows)


def _read_mat(path: Path, mapping: dict, variable: str | None) -> tuple[dict[str, np.ndarray], dict]:
    """Rows by our names, from QUARC's layout: a matrix with time in row 1, a signal per row; a
    Simulink "To Workspace" structure with time, or one vector per signal named as our columns
    (or a lab's header) are read into that layout; any other is refused naming what it holds."""
    try:
        content = scipy.io.loadmat(str(path))
    except Exception as error:  # scipy raises several types for a damaged file
        raise RecordingError(f"{path.name}: not a readable .mat file ({error})") from None
    matrices = {
        k: v
        for k, v in content.items()
        if not k.startswith("__") and isinstance(v, np.ndarray) and v.ndim == 2 and v.dtype.kind in "fiu"
    }
    for key, value in content.items():
        if not key.startswith("__") and isinstance(value, np.ndarray) and (layout := _simulink(key, value)) is not None:
            matrices[key] = layout  # a Simulink structure, as QUARC's layout
    if variable is None and (vectors := _vectors(content)) is not None and not mapping:
        matrices = {vectors[0]: vectors[1]}
    if variable is not None:
        if variable not in matrices:
            raise RecordingError(
                f"{path.name}: no numeric matrix {variable!r}; it holds: {', '.join(matrices) or 'none'}"
            )
        name, matrix = variable, matrices[variable]
    elif len(matrices) == 1:
        name, matrix = next(iter(matrices.items()))
    else:
        held = ", ".join(
            f"{k} ({'×'.join(map(str, v.shape))} {v.dtype.kind == 'V' and 'structure' or 'array'})"
            for k, v in content.items()
            if not k.startswith("__") and isinstance(v, np.ndarray)
        )
        raise RecordingError(
            f"{path.name}: holds {held or 'no arrays'}; calibrate reads QUARC's layout (one matrix, time in row 1, "
            "a signal per row: name it with mat_variable when there are several), a Simulink To Workspace "
            "structure with time, or one vector per signal named time_s, gap_meas_mm, current_A, voltage_V"
        )
    nrows, ncols = matrix.shape
    if nrows > ncols:
        raise RecordingError(
            f"{path.name}: matrix {name!r} is {nrows}×{ncols}; QUARC's layout has one row per "
            "signal (time first) and one column per sample: transpose it"
        )
    mapping = {k: int(v) if isinstance(v, str) and v.isdigit() else v for k, v in mapping.items() if v != k}
    for key, value in mapping.items():
        if not isinstance(value, int):
            raise FieldError("column_map", "a .mat signal is given by its row number (row 1 is time)", value, key=key)
        if not 1 <= value <= nrows:
            detail = f"matrix {name!r} has rows 1–{nrows} (row 1 is time)"
            raise FieldError("column_map", literal(detail), value, key=key)
    if mapping:
        rows = {"time_s": 1} | dict(mapping)
        clash = [k for k, v in mapping.items() if v == rows["time_s"] and k != "time_s"]
        if clash:
            raise FieldError("column_map", "that row is time_s", rows["time_s"], key=clash[0])
    else:
        rows = {n: i + 1 for i, n in enumerate(MAT_DEFAULT_ROWS) if i < nrows}
        refusal = _mat_order_refusal(name, matrix)
        if refusal is not None:
            raise RecordingError(f"{path.name}: {refusal}")
    numbers = np.arange(1, ncols + 1)
    raw = {key: np.asarray(matrix[row - 1], dtype=float) for key, row in rows.items()}
    where = {key: (f"row {row} of {name!r}", "column", numbers) for key, row in rows.items()}
    return raw, where


def _plausible_rows(matrix: np.ndarray, rows: dict[str, int], period_s: float) -> bool:
    """Each row holds what its role says: the gap (mm), current, voltage and command within the
    plant's limits, the current and voltage obeying the coil's law, the reference not the measured
    gap (``reads_as_the_gap``: the sensor's noise and ADC against a slew-limited path)."""
    value = {role: np.asarray(matrix[row - 1], dtype=float) for role, row in rows.items()}
    if not np.all(np.isfinite(matrix)):
        return False
    if gap_problem(value["gap_meas_mm"] * 1e-3) or current_problem(value["current_A"]):
        return False
    if voltage_problem(value["voltage_V"]) or not obeys_coil_law(value["current_A"], value["voltage_V"], period_s):
        return False
    if "current_cmd_A" in value and current_problem(value["current_cmd_A"]):
        return False
    if "ref_mm" in value:
        gap_m, ref_m = value["gap_meas_mm"] * 1e-3, value["ref_mm"] * 1e-3
        if reads_as_the_gap(ref_m, gap_m) or gap_problem(ref_m):
            return False
    return True


def _mat_order_refusal(name: str, matrix: np.ndarray) -> str | None:
    """QUARC's row order checked by the rows' values: None if it holds, or no order does (the
    columns' own checks then say what is wrong); else the refusal naming the order the values
    say, as the ``--column`` options that state it."""
    nrows = matrix.shape[0]
    roles = MAT_DEFAULT_ROWS[1:nrows]
    if len(roles) < 3 or matrix.shape[1] < 3:
        return None
    steps = np.diff(matrix[0])
    period = float(np.median(steps)) if steps.size else 0.0
    if not (period > 0 and math.isfinite(period)):
        return None
    default = {role: i + 2 for i, role in enumerate(roles)}
    if _plausible_rows(matrix, default, period):
        return None
    for order in itertools.permutations(range(2, nrows + 1), len(roles)):
        rows = dict(zip(roles, order))
        if _plausible_rows(matrix, rows, period):
            options = " ".join(f"--column {role}={row}" for role, row in rows.items())
            return (
                f"matrix {name!r}'s rows are not in QUARC's order ({', '.join(MAT_DEFAULT_ROWS[:nrows])}): by their "
                f"values row {rows['gap_meas_mm']} is the gap [mm], row {rows['current_A']} the current, row "
                f"{rows['voltage_V']} the voltage; say so: {options}"
            )
    return None


def _build_recording(path: Path, raw: dict[str, np.ndarray], where: dict, expected_rate_hz: float | None) -> Recording:
    """The checks, then SI units; ``where[name]`` says how to point at a sample of a column."""
    raw.pop(_HEADER, None)
    _check_columns(path.name, raw, where.pop(_HEADER, None))
    _check_finite(path.name, raw, where)
    rate = _check_time(path.name, raw["time_s"], where["time_s"], expected_rate_hz)
    sources = {column: _source_of(where[column][0], column) for column in raw}
    in_si = {c: raw[c] * COLUMNS[c][1] for c in raw}
    swapped = swap_refusal(in_si, sources, 1 / rate)
    if swapped is not None:
        raise RecordingError(f"{path.name}: {swapped}")
    si: dict[str, np.ndarray] = {}
    for column, values in raw.items():
        field_name, scale, _ = COLUMNS[column]
        label, _, _ = where[column]
        refusal = column_refusal(column, values * scale, label, _source_of(label, column), values)
        if refusal is not None:
            raise RecordingError(f"{path.name}: {refusal}")
        si.setdefault(field_name, values * scale)  # the first of gap_meas_mm, gap_meas_m, sensor_V wins
    swapped = reference_swap_refusal(in_si, sources)  # after each column's own check (a flat gap: no motion)
    if swapped is not None:
        raise RecordingError(f"{path.name}: {swapped}")
    if "gap_meas_mm" not in raw and "gap_meas_m" not in raw:  # the sensor's volts, as the gap they read
        refusal = column_refusal(
            "gap_meas_m",
            nominal_params().travel_m - SensorParams().readout_m_per_V * si["sensor_V"],
            where["sensor_V"][0],
            "sensor_V",
            raw["sensor_V"],
        )
        if refusal is not None:
            raise RecordingError(f"{path.name}: {refusal} (read from sensor_V)")
    if "gap_meas_m" not in si:  # the sensor's volts, read as the rig's software does
        si["gap_meas_m"] = nominal_params().travel_m - SensorParams().readout_m_per_V * si["sensor_V"]
    t = si["time_s"]
    return Recording(
        time_s=t - t[0],
        gap_meas_m=si["gap_meas_m"],
        current_A=si["current_A"],
        voltage_V=si["voltage_V"],
        rate_hz=rate,
        ref_m=si.get("ref_m"),
        current_cmd_A=si.get("current_cmd_A"),
        source=str(path),
        # our columns, each with the file's it was read from where they differ (a .mat's row number)
        columns=tuple(c if sources[c] == c else f"{c} ← {sources[c]}" for c in raw),
    )


def _source_of(label: str, column: str) -> str:
    """The file's column a ``where`` label names ("column 'I'" → I, "row 3 of 'x'" → 3)."""
    if label.startswith("column "):
        return label[len("column ") :].strip("'")
    if label.startswith("row "):
        return label.split()[1]
    return column


def _check_columns(name: str, raw: dict[str, np.ndarray], header: list[str] | None) -> None:
    """Every column needed is there; else the file's own columns and the ``--column`` that maps one."""
    has = ", ".join(header) if header is not None else ", ".join(raw) or "none"
    for column in _REQUIRED:
        if column not in raw:
            source = _likely(column, header) if header else None
            hint = f"--column {column}={source or 'SOURCE'}"
            raise RecordingError(
                f"{name}: no column {column!r} ({COLUMNS[column][2]}); the file's columns are: {has}; "
                f"name the one that holds it: {hint}"
            )
    if not any(c in raw for c in _GAP_COLUMNS):
        source = _likely("gap_meas_mm", header) if header else None
        raise RecordingError(
            f"{name}: no measured gap: a column gap_meas_mm (or gap_meas_m, or sensor_V) is needed; "
            f"the file's columns are: {has}; name the one that holds it: --column gap_meas_mm={source or 'SOURCE'}"
        )


#: Words a lab's header uses for each of our columns (lower case), to suggest a --column.
_ALIASES = {
    "time_s": ("time", "t", "zeit", "temps", "seconds", "sec"),
    "current_A": ("current", "i", "i_coil", "icoil", "coil_current", "strom", "courant", "ic"),
    "voltage_V": ("voltage", "v", "u", "v_coil", "vcoil", "coil_voltage", "spannung", "tension", "vm", "amp"),
    "gap_meas_mm": ("gap", "position", "x", "xb", "x_b", "ball", "ball_position", "pos", "y"),
}


def _likely(column: str, header: list[str]) -> str | None:
    """The file's column a lab most likely used for ours, by its name (before any unit)."""
    words = _ALIASES.get(column, ())
    for cell in header:
        stem = re.sub(r"[\s_]*[\[(]?(m?a|m?v|mm|m|µm|um|m?s)[\])]?$", "", cell.strip().lower())
        if stem in words:
            return cell
    return None


def _check_finite(name: str, raw: dict[str, np.ndarray], where: dict) -> None:
    for column, values in raw.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            label, unit, numbers = where[column]
            raise RecordingError(
                f"{name}: {label} ({column}), {unit} {numbers[bad[0]]}: {float(values[bad[0]])!r}; "
                f"every value must be a finite number ({bad.size} are not)"
            )


def check_rate(rate_hz: object) -> float:
    """The rate a user says the recording has (``rate_hz``, ``--rate``): a finite number > 0 [Hz]."""
    return real_number(rate_hz, "rate_hz", unit="Hz", positive=True)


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
        raise RecordingError(
            f"{name}: {label} (time_s), {unit} {numbers[k]}: t = {t[k]!r} s is not after "
            f"{unit} {numbers[k - 1]} (t = {t[k - 1]!r} s); time must increase"
        )
    period = float(np.median(steps))
    off = np.flatnonzero(np.abs(steps - period) > PERIOD_TOLERANCE * period)
    if off.size:
        k = off[0] + 1
        raise RecordingError(
            f"{name}: {label} (time_s), {unit} {numbers[k]}: a step of {steps[k - 1] * 1e3:.6g} ms; "
            f"the recording must be sampled uniformly, every {period * 1e3:.6g} ms "
            f"(±{PERIOD_TOLERANCE:.0%})"
        )
    rate = 1.0 / period
    refusal = period_refusal(period, _source_of(label, "time_s"))
    if refusal is not None:
        raise RecordingError(f"{name}: {refusal}")
    if expected_rate_hz is not None and abs(rate - expected_rate_hz) > PERIOD_TOLERANCE * expected_rate_hz:
        raise RecordingError(
            f"{name}: time_s steps by {period * 1e3:.6g} ms ({rate:.6g} Hz), "
            f"but the rate asked for is {expected_rate_hz:g} Hz"
        )
    timestep = physics_step_s()
    n_sub = round(period / timestep)
    if n_sub < 1 or abs(n_sub * timestep - period) > PERIOD_TOLERANCE * period:
        raise RecordingError(
            f"{name}: sampled at {rate:.6g} Hz; the twin's control period must be a whole number "
            f"of its {timestep * 1e3:g} ms physics steps ({1 / timestep:g}/n Hz)"
        )
    rate = 1.0 / (n_sub * timestep)
    if t.size / rate < MIN_DURATION_S:
        raise RecordingError(
            f"{name}: {t.size / rate:.3g} s of data ({t.size} samples at {rate:g} Hz); "
            f"calibrate needs at least {MIN_DURATION_S:g} s to fit and to hold a part out"
        )
    return rate
