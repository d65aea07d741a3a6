"""``maglev calibrate RECORDING``: load the recording, calibrate, write the outputs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from maglev.calibrate.fit import Calibration, calibrate
from maglev.calibrate.recording import load_recording
from maglev.calibrate.report import write_calibration
from maglev.calibrate.windows import DEFAULT_WINDOW_S
from maglev.outputs import OutputDir


def calibrate_command(
    recording_path: Path | str,
    out_dir: Path | str | OutputDir,
    fit: Sequence[str] | str | None = None,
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
    a checked ``maglev.request.CalibrateRequest``'s fields (``maglev.api.execute_calibrate``);
    whatever cannot be honoured (a name that cannot be fitted or held, a value beyond the plant,
    an implausible recording) is a ``ConfigError`` naming it, before anything is written.
    """
    recording = load_recording(recording_path, column_map, rate_hz, mat_variable=mat_variable)
    calibration = calibrate(recording, fit, fixed, window_s=window_s, progress=progress)
    output = out_dir if isinstance(out_dir, OutputDir) else OutputDir.claim("calibrate", out_dir, force=True)
    with output as staging:
        write_calibration(calibration, staging)
    return calibration
