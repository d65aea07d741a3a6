"""Calibration speed (issue #14): a 20 s recording calibrated in under a minute.

The recording is the twin's, PIV on the eq. (37) servo reference from the post, with every
constant perturbed (K_m +10 %, R_c −20 %, L_c +20 %, sensor gain +5 %, offset +0.5 mm, a
2-sample command delay), sensor noise and the 12-bit ADC, and the ball put down at the end.
The wall time is that of ``calibrate`` (reading the CSV included), default settings: every
60 ms window of the first 16 s.

Coverage (issue #25), the long version of the test's 20 recordings: ``COVERAGE_RECORDINGS``
recordings of ``COVERAGE_DURATION_S`` with the same constants and independent sensor noise;
for each fitted constant, the fraction whose 95 % interval holds the truth (at least 90 %
asked), and how the interval compares with the errors' own spread.

Long recordings (issue #36, ``--long``): a 130 s recording, about 10 MB of CSV, through
``maglev calibrate`` in a child process: its wall time and peak memory (targets 120 s, 1 GB).

Run: ``python -m benchmarks.bench_calibrate`` (``--json`` for the numbers; ``--coverage`` for
the coverage, some minutes; ``--long`` for the long recording).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from benchmarks.common import machine
from maglev.calibrate import DEFAULT_FIT, calibrate, load_recording
from tests.support.recordings import twin_recording

DURATION_S = 20.0
TARGET_S = 60.0
PERTURBED = dict(
    controller="piv",
    km_scale=1.1,
    resistance_scale=0.8,
    inductance_scale=1.2,
    sensor_gain_scale=1.05,
    sensor_offset_mm=0.5,
    delay_samples=2,
    stop_s=0.5,
    seed=7,
)


def main() -> dict:
    print(f"machine: {machine()}, mujoco {mujoco.__version__}")
    made = twin_recording(DURATION_S, **PERTURBED)
    with tempfile.TemporaryDirectory() as folder:
        path = made.write_csv(Path(folder) / "recording.csv")
        start = time.perf_counter()
        calibration = calibrate(load_recording(path), progress=False)
        wall = time.perf_counter() - start
    print(
        f"{DURATION_S:g} s recording, {calibration.windows} windows of {calibration.window_s * 1e3:g} ms, "
        f"{calibration.evaluations} evaluations, {calibration.rollouts} rollouts: "
        f"wall {wall:.1f} s (target < {TARGET_S:g} s)"
    )
    errors = {}
    for name in DEFAULT_FIT:
        value, truth = calibration.values[name], made.truth[name]
        if name in ("sensor_offset_mm", "delay_ms"):
            errors[name] = value - truth
            text = f"{value - truth:+.4f} {'mm' if name == 'sensor_offset_mm' else 'ms'}"
        else:
            errors[name] = value / truth - 1
            text = f"{(value / truth - 1) * 100:+.3f} %"
        print(f"  {name:<22}{value:<14.6g} truth {truth:<14.6g} error {text}")
    v = calibration.validation
    print(
        f"  held-out NRMSE: gap {v.nrmse_gap:.4f} (nominal {v.nominal_nrmse_gap:.3f}), "
        f"current {v.nrmse_current:.4f} (nominal {v.nominal_nrmse_current:.3f})"
    )
    return {
        "duration_s": DURATION_S,
        "wall_s": wall,
        "target_s": TARGET_S,
        "windows": calibration.windows,
        "evaluations": calibration.evaluations,
        "rollouts": calibration.rollouts,
        "errors": errors,
        "nrmse_gap": v.nrmse_gap,
        "nrmse_current": v.nrmse_current,
    }


COVERAGE_RECORDINGS = 50
COVERAGE_DURATION_S = 6.0


def coverage(recordings: int = COVERAGE_RECORDINGS, duration_s: float = COVERAGE_DURATION_S) -> dict:
    """How often each fitted constant's 95 % interval holds the truth over independent noise."""
    settings = dict(PERTURBED, stop_s=0.0)
    inside: dict[str, int] = {}
    errors: dict[str, list[float]] = {}
    widths: dict[str, list[float]] = {}
    for k in range(recordings):
        made = twin_recording(duration_s, **settings | dict(seed=1000 + k))
        with tempfile.TemporaryDirectory() as folder:
            calibration = calibrate(load_recording(made.write_csv(Path(folder) / "r.csv")), progress=False)
        for name in calibration.fitted_constants:
            error = calibration.values[name] - made.truth[name]
            inside[name] = inside.get(name, 0) + int(abs(error) <= calibration.ci95[name])
            errors.setdefault(name, []).append(error)
            widths.setdefault(name, []).append(calibration.ci95[name])
    out = {}
    print(f"coverage of the 95 % intervals, {recordings} recordings of {duration_s:g} s (independent noise):")
    for name, count in inside.items():
        spread = 1.96 * float(np.std(errors[name]))
        out[name] = {"covered": count / recordings, "mean_half_width": float(np.mean(widths[name])), "spread95": spread}
        print(
            f"  {name:<22}{count / recordings:6.0%} covered; mean half-width {np.mean(widths[name]):.3g}, "
            f"1.96·std of the errors {spread:.3g}"
        )
    return out


LONG_DURATION_S = 130.0
LONG_TARGET_S, LONG_TARGET_MB = 120.0, 1024.0


def long_recording(duration_s: float = LONG_DURATION_S) -> dict:
    """Issue #36: a 10 MB recording (130 s at 1 kHz) calibrated within 120 s and 1 GB, as a user
    types it: ``maglev calibrate`` in a child process, its wall time and peak resident memory."""
    import resource
    import subprocess

    made = twin_recording(duration_s, **PERTURBED)
    with tempfile.TemporaryDirectory() as folder:
        path = made.write_csv(Path(folder) / "long.csv")
        size_mb = path.stat().st_size / 1e6
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "maglev", "calibrate", str(path), "--quiet", "--out", str(Path(folder) / "out")],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak_mb, cpu_s = usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime
    load = os.getloadavg()[0]
    print(
        f"{duration_s:g} s recording, {size_mb:.1f} MB: maglev calibrate exit {done.returncode}, wall {wall:.1f} s "
        f"(target < {LONG_TARGET_S:g} s; CPU {cpu_s:.1f} s, load average {load:.1f} on {os.cpu_count()} cores), "
        f"peak memory {peak_mb:.0f} MB (target < {LONG_TARGET_MB:g} MB)"
    )
    if done.returncode:
        print(done.stderr.strip())
    return {
        "size_mb": size_mb,
        "wall_s": wall,
        "cpu_s": cpu_s,
        "load": load,
        "peak_mb": peak_mb,
        "exit": done.returncode,
    }


if __name__ == "__main__":
    result = coverage() if "--coverage" in sys.argv else long_recording() if "--long" in sys.argv else main()
    if "--json" in sys.argv:
        json.dump(result, sys.stdout, indent=2)
