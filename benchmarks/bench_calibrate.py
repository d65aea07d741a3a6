"""Calibration speed (issue #14): a 20 s recording calibrated in under a minute.

The recording is the twin's, PIV on the eq. (37) servo reference from the post, with every
constant perturbed (K_m +10 %, R_c −20 %, L_c +20 %, sensor gain +5 %, offset +0.5 mm, a
2-sample command delay), sensor noise and the 12-bit ADC, and the ball put down at the end.
The wall time is that of ``calibrate`` (reading the CSV included), default settings: every
60 ms window of the first 16 s.

Run: ``python -m benchmarks.bench_calibrate`` (``--json`` for the numbers).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from benchmarks.common import machine
from benchmarks.recordings import twin_recording
from maglev.calibrate import DEFAULT_FIT, calibrate, load_recording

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


if __name__ == "__main__":
    result = main()
    if "--json" in sys.argv:
        json.dump(result, sys.stdout, indent=2)
