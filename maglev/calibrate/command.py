"""``maglev calibrate RECORDING``: its request (``CalibrateRequest``, the command line's and
``maglev.calibrate_recording``'s), and the command: load the recording, calibrate, write the outputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import BeforeValidator, field_validator

from maglev.calibrate.constants import QUANTITIES
from maglev.calibrate.fit import Calibration, calibrate
from maglev.calibrate.recording import check_column_map, load_recording
from maglev.calibrate.report import write_calibration
from maglev.calibrate.windows import DEFAULT_WINDOW_S
from maglev.outputs import OutputDir
from maglev.request import FieldError, Flag, OutDir, Request, as_path, names_list, real_number


class CalibrateRequest(Request):
    """``maglev calibrate`` / ``maglev.calibrate_recording``: fit the plant's constants to the
    ``recording`` (CSV or QUARC .mat), written into ``out_dir`` (default a fresh
    ``runs/calibrate/<time>/``).  ``fit``: the names to fit (None: the default set); ``fixed``:
    constants held at a measured value, in their units; ``columns``: our column → the file's
    column (a .mat file: its row), ``SOURCE*SCALE`` to convert a unit; ``rate_hz``: the rate the
    recording must have; ``mat_variable``: the .mat variable holding the matrix.

    Here the shape of each is checked (a list of names, numbers, a positive rate, a column map
    of our columns); which names can be fitted or held and at what values, and whether the
    recording is plausible, the calibration checks (:func:`calibrate_command`), as it does for
    any caller."""

    recording: Annotated[Path, BeforeValidator(lambda v: as_path(v, "recording"))]
    out_dir: OutDir = None
    force: Flag = False
    fit: list[str] | None = None
    fixed: dict[str, float] = {}
    columns: dict[str, str | int] = {}
    rate_hz: float | None = None
    mat_variable: str | None = None
    progress: Flag = True

    @field_validator("fit", mode="before")
    @classmethod
    def _fit(cls, fit: Any) -> Any:
        return None if fit is None else list(names_list(fit, "fit", "constants' names"))

    @field_validator("fixed", mode="before")
    @classmethod
    def _fixed(cls, fixed: Any) -> dict[str, float]:
        if fixed is None:
            return {}
        if not isinstance(fixed, Mapping):
            raise FieldError("fixed", "must be a mapping of constants to the values to hold", fixed)
        held = {}
        for name, value in fixed.items():
            if not isinstance(name, str):
                raise FieldError("fixed", "its keys must be constants' names (text)", name)
            unit = QUANTITIES[name][0] if name in QUANTITIES else ""
            held[name] = real_number(value, "fixed", unit=unit, key=name)
        return held

    @field_validator("columns", mode="before")
    @classmethod
    def _columns(cls, columns: Any) -> dict[str, str | int]:
        if columns is None:
            return {}
        check_column_map(columns, "columns")
        return dict(columns)

    @field_validator("rate_hz", mode="before")
    @classmethod
    def _rate(cls, rate_hz: Any) -> float | None:
        return None if rate_hz is None else real_number(rate_hz, "rate_hz", unit="Hz", positive=True)


def calibrate_command(
    recording_path: Path | str,
    out_dir: Path | str | OutputDir,
    fit: Sequence[str] | None = None,
    column_map: Mapping[str, str | int] | None = None,
    rate_hz: float | str | None = None,
    progress: bool = True,
    *,
    fixed: Mapping[str, float | str] | None = None,
    mat_variable: str | None = None,
    window_s: float = DEFAULT_WINDOW_S,
) -> Calibration:
    """``maglev calibrate RECORDING``: load, calibrate, write ``out_dir`` (nothing on error).

    ``out_dir`` is the command's claimed :class:`~maglev.outputs.OutputDir` (all or nothing, the
    one output policy), or a directory written into as ``--force`` would.  The front ends give
    a checked :class:`CalibrateRequest`'s fields (``maglev.api.execute_calibrate``);
    whatever cannot be honoured (a name that cannot be fitted or held, a value beyond the plant,
    an implausible recording) is a ``ConfigError`` naming it, before anything is written.
    """
    recording = load_recording(recording_path, column_map, rate_hz, mat_variable=mat_variable)
    calibration = calibrate(recording, fit, fixed, window_s=window_s, progress=progress)
    output = out_dir if isinstance(out_dir, OutputDir) else OutputDir.claim("calibrate", out_dir, force=True)
    with output as staging:
        write_calibration(calibration, staging)
    return calibration
