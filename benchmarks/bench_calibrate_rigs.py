"""Calibration on recordings the twin did not make (issue #36): coverage, the ladder, launches.

Every recording is the independent rig's (``tests.support.independent``: a ``solve_ivp`` model
written apart from the twin, a hard-stop post, its own sensor and 12-bit ADC), in closed loop
with the project's PIV and current loop (``tests.support.rigs``):

- ``--coverage N``: N rigs with random constants (K_m ×0.7–2.0, R_c 6–16 Ω, L_c ×0.7–1.4,
  sensor gain ×0.97–1.03, offset ±0.3 mm, a 0–3 ms delay, 1 kHz or 500 Hz, 5–15 s), from the
  post where the rail can lift the ball, else levitating and put down at the end (a rig whose
  rail cannot hold the ball at the pattern's 10.5 mm is drawn again: it records no flight); for each
  constant, how many 95 % intervals hold the truth (issue: at least 18 of 20), how many are judged
  to fit (at least 18), and how many carry a drift note (none: the rigs do not drift);
- ``--beyond``: the four rigs beyond the ideal law (force ∝ x^-2.2, ∝ 1/(x + 0.3 mm)², K_m 10 %
  saturated at 2 A, a quadratic sensor): the rung chosen, the verdict, the gain's error;
- ``--launched N``: N rigs held at 3 mm from the magnet and let go to the servo.

Run: ``python -m benchmarks.bench_calibrate_rigs --coverage 20 --beyond --launched 4`` (some
minutes; ``--json`` for the numbers).  The results are in ``docs/calibration.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from benchmarks.common import machine
from maglev.calibrate import RecordingError, calibrate
from tests.support.independent import Rig
from tests.support.rigs import QUANSER, as_recording, can_lift_off, random_levitating_truth, record_rig

#: The four rigs beyond the ideal law: (the term calibrate names, its truth, the rig).
BEYOND = {
    "force ∝ x^-2.2": ("force_exponent", 2.2, Rig(exponent=2.2)),
    "force ∝ 1/(x + 0.3 mm)²": ("force_gap_offset_mm", 0.3, Rig(gap_offset_m=3e-4)),
    "K_m 10 % saturated at 2 A": ("km_saturation_per_A2", 1 / 36, Rig(saturation_per_A2=1 / 36)),
    "a quadratic sensor": ("sensor_quadratic_per_mm", 0.004, Rig(sensor_quadratic_per_m=4.0)),
}


def _error(name: str, value: float, truth: float) -> str:
    if name in ("sensor_offset_mm", "delay_ms"):
        return f"{(value - truth) * (1e3 if name == 'sensor_offset_mm' else 1):+.3g}"
    return f"{(value / truth - 1) * 100:+.3g} %"


def _covered(calibration, truth: dict) -> dict[str, bool]:
    out = {}
    for name in calibration.fitted:
        if name == "delay_ms":
            out[name] = calibration.values[name] == truth[name]
        elif name in truth:
            out[name] = abs(calibration.values[name] - truth[name]) <= calibration.ci95[name]
    return out


def coverage(n: int, seed: int = 3636) -> dict:
    """N random rigs: the intervals' coverage, the verdicts, the drift notes."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        truth, rate, duration = random_levitating_truth(rng)
        start = "post" if can_lift_off(truth) else "levitating"
        log = record_rig(truth, duration, seed=1000 + k, rate_hz=rate, start=start, stop_s=0.5)
        began = time.perf_counter()
        try:
            calibration = calibrate(as_recording(log, rate), progress=False)
        except RecordingError as error:  # refused in one line: a recording calibrate cannot use
            rows.append({"rig": k, "rate_hz": rate, "duration_s": duration, "start": start, "refused": str(error)})
            print(f"  rig {k:2d}: {rate:g} Hz, {duration:4.1f} s from the {start:<10} refused: {error}", flush=True)
            continue
        wall = time.perf_counter() - began
        row = {
            "rig": k,
            "rate_hz": rate,
            "duration_s": duration,
            "start": start,
            "fits": calibration.verdict.fits,
            "rung": [name for name in calibration.fitted if name not in QUANSER],
            "drift_note": any(note.startswith("Drift:") for note in calibration.notes),
            "covered": _covered(calibration, truth),
            "errors": {name: _error(name, calibration.values[name], truth[name]) for name in QUANSER},
            "ci95": {name: calibration.ci95.get(name) for name in QUANSER},
            "wall_s": wall,
        }
        rows.append(row)
        print(
            f"  rig {k:2d}: {rate:g} Hz, {duration:4.1f} s from the {start:<10} fits {row['fits']!s:<5} "
            f"rung {row['rung'] or 'ideal'} drift note {row['drift_note']!s:<5} "
            f"misses {[name for name, inside in row['covered'].items() if not inside] or 'none'} ({wall:.0f} s)",
            flush=True,
        )
    names = list(QUANSER)
    fitted = [r for r in rows if "refused" not in r]
    held = {name: sum(r["covered"].get(name, False) for r in fitted) for name in names}
    reported = {name: sum(name in r["covered"] for r in fitted) for name in names}
    summary = {
        "recordings": n,
        "covered": held,
        "reported": reported,
        "refused": len(rows) - len(fitted),
        "fits": sum(r["fits"] for r in fitted),
        "drift_notes": sum(r["drift_note"] for r in fitted),
        "rungs": sum(bool(r["rung"]) for r in fitted),
    }
    print(
        f"coverage over {n} (held/reported): "
        + ", ".join(f"{name} {held[name]}/{reported[name]}" for name in names)
        + f"; refused {summary['refused']}; judged to fit {summary['fits']}; drift notes {summary['drift_notes']}; "
        + f"rungs {summary['rungs']}"
    )
    return {"summary": summary, "rows": rows}


def beyond() -> list[dict]:
    """The four rigs beyond the ideal law."""
    rows = []
    for plant, (term, value, rig) in BEYOND.items():
        calibration = calibrate(as_recording(record_rig(QUANSER, 6.0, rig=rig, seed=12)), progress=False)
        ladder = calibration.ladder
        truth = QUANSER | {term: value}
        row = {
            "plant": plant,
            "chosen": ladder.chosen,
            "ambiguous": list(ladder.ambiguous),
            "unidentified": list(ladder.unidentified),
            "fits": calibration.verdict.fits,
            "gain_error": _error("sensor_gain_mm_per_V", calibration.values["sensor_gain_mm_per_V"], 2.83),
            "term_value": calibration.values.get(term) if term in calibration.fitted else None,
            "term_ci95": calibration.ci95.get(term),
            "covered": _covered(calibration, truth),
            "verdict": calibration.verdict.text,
        }
        rows.append(row)
        print(
            f"  {plant}: chosen {row['chosen']}, not told apart {row['ambiguous']}, fits {row['fits']}, "
            f"gain {row['gain_error']}, {term} = {row['term_value']} ± {row['term_ci95']}",
            flush=True,
        )
    return rows


def launched(n: int, seed: int = 37) -> list[dict]:
    """N rigs held at 3 mm and let go to the servo."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        truth, _, _ = random_levitating_truth(rng)
        truth["delay_ms"] = 0.0
        log = record_rig(truth, 8.0, seed=2000 + k, start="launched", stop_s=0.5)
        try:
            calibration = calibrate(as_recording(log), progress=False)
        except RecordingError as error:
            rows.append({"rig": k, "closest_mm": float(np.min(log["gap_m"]) * 1e3), "refused": str(error)})
            print(f"  launched {k}: refused: {error}", flush=True)
            continue
        row = {
            "rig": k,
            "closest_mm": float(np.min(log["gap_m"]) * 1e3),
            "fits": calibration.verdict.fits,
            "drift_note": any(note.startswith("Drift:") for note in calibration.notes),
            "covered": _covered(calibration, truth),
            "notes": list(calibration.notes),
        }
        rows.append(row)
        print(
            f"  launched {k}: closest {row['closest_mm']:.2f} mm, fits {row['fits']}, drift note {row['drift_note']}, "
            f"misses {[name for name, inside in row['covered'].items() if not inside] or 'none'}",
            flush=True,
        )
    return rows


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coverage", type=int, default=0, metavar="N")
    parser.add_argument("--beyond", action="store_true")
    parser.add_argument("--launched", type=int, default=0, metavar="N")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    print(f"machine: {machine()}")
    out: dict = {}
    if args.coverage:
        out["coverage"] = coverage(args.coverage)
    if args.beyond:
        out["beyond"] = beyond()
    if args.launched:
        out["launched"] = launched(args.launched)
    if args.json:
        json.dump(out, sys.stdout, indent=2, default=str)
        print()
    return out


if __name__ == "__main__":
    main()
