"""Recordings of the independent rig (``tests.support.independent``) as calibration reads them.

A rig's run: the project's PIV and current loop in closed loop with the independent model
(no MuJoCo, a hard-stop post, its own sensor and 12-bit ADC), on the eq. (37) servo reference,
from the post (Quanser's start) or, for a rig too weak or too hot to lift the ball off its post
at 24 V, levitating (bumpless: PIV's integral holds what its feed-forward lacks), or launched:
held near the magnet and let go to the servo.  ``random_truth`` draws issue #36's random rigs.
"""

from __future__ import annotations

import math

import numpy as np

from maglev.calibrate import Recording
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import RunConfig
from maglev.sim.references import servo_pattern_mm
from tests.support.independent import IDEAL, K_READOUT, KM, MASS, RAIL, RS, TRAVEL, G, L, R, Rig, record_independent
from tests.support.recordings import servo_reference_m

#: The constants calibrate fits, at Quanser's values (the ideal rig).
QUANSER = {
    "km": KM,
    "coil_resistance_ohm": R - RS,
    "inductance_H": L,
    "sensor_gain_mm_per_V": K_READOUT * 1e3,
    "sensor_offset_mm": 0.0,
    "delay_ms": 0.0,
}


def can_lift_off(truth: dict) -> bool:
    """The rail's current, 24 V/(R_c + R_s), lifts the ball off the post: I ≥ T_b·√(2·M·g/K_m)."""
    return RAIL / (truth["coil_resistance_ohm"] + RS) >= TRAVEL * math.sqrt(2 * MASS * G / truth["km"])


def can_levitate(truth: dict, gap_m: float = 0.0105, margin: float = 0.9) -> bool:
    """The rail holds the ball at the servo pattern's largest gap with ``margin`` of its current
    to spare: I_c0(x) = x·√(2·M·g/K_m) ≤ margin·24 V/(R_c + R_s).  A rig that cannot records no flight."""
    return gap_m * math.sqrt(2 * MASS * G / truth["km"]) <= margin * RAIL / (truth["coil_resistance_ohm"] + RS)


def record_rig(
    truth: dict,
    duration_s: float = 6.0,
    *,
    rig: Rig = IDEAL,
    seed: int = 11,
    rate_hz: float = 1000.0,
    start: str = "post",
    launch_gap_m: float = 0.003,
    launch_velocity_m_s: float = -0.15,
    stop_s: float = 0.0,
) -> dict[str, np.ndarray]:
    """The rig's log (``record_independent``'s columns).  ``start``: "post", "levitating" (at the
    pattern's first value) or "launched" (thrown up at ``launch_velocity_m_s`` from ``launch_gap_m``,
    then caught by the servo).
    The last ``stop_s`` the amplifier is off: the ball is put down on the post (the end of a session)."""
    controller = build_controller(RunConfig(controller="piv", rate_hz=rate_hz))
    current_loop = design_plant(rate_hz).current_loop()
    if start == "post":
        reference, levitating = servo_reference_m(duration_s, rate_hz, TRAVEL), None
    elif start in ("levitating", "launched"):
        reference = servo_pattern_mm(np.arange(round(duration_s * rate_hz)) / rate_hz) * 1e-3
        ratio = truth["sensor_gain_mm_per_V"] / (K_READOUT * 1e3)
        first = float(reference[0])
        # the true gap at which the rig's sensor reads the first reference (levitating), or the launch gap
        levitating = (
            TRAVEL - truth["sensor_offset_mm"] * 1e-3 - ratio * (TRAVEL - first)
            if start == "levitating"
            else launch_gap_m
        )
        current = levitating * math.sqrt(2 * MASS * G / truth["km"])  # bumpless: PIV's integral holds the rest
        integral = controller.integrator
        integral.initial = min(max(current - controller.design.kff_A_per_m * first, integral.low), integral.high)
    else:
        raise ValueError(f"start = {start!r}: must be 'post', 'levitating' or 'launched'")
    return record_independent(
        controller,
        current_loop,
        reference,
        1 / rate_hz,
        km=truth["km"],
        resistance_ohm=truth["coil_resistance_ohm"] + RS,
        inductance_H=truth["inductance_H"],
        sensor_gain_m_per_V=truth["sensor_gain_mm_per_V"] * 1e-3,
        sensor_offset_m=truth["sensor_offset_mm"] * 1e-3,
        noise_std_m=5e-6,
        ideal_sensor=False,
        delay_samples=round(truth["delay_ms"] * 1e-3 * rate_hz),
        seed=seed,
        rig=rig,
        levitating_m=levitating,
        velocity_m_s=launch_velocity_m_s if start == "launched" else 0.0,
        release=(len(reference) - round(stop_s * rate_hz), 0.0) if stop_s > 0 else None,
    )


def as_recording(log: dict, rate_hz: float = 1000.0, source: str = "rig") -> Recording:
    """What the rig's DAQ logged, as calibrate's Recording."""
    return Recording(
        time_s=log["time_s"],
        gap_meas_m=log["gap_meas_m"],
        current_A=log["current_meas_A"],
        voltage_V=log["voltage_V"],
        rate_hz=rate_hz,
        ref_m=log["ref_m"],
        current_cmd_A=log["current_cmd_A"],
        source=source,
    )


def random_levitating_truth(rng: np.random.Generator) -> tuple[dict, float, float]:
    """``random_truth`` drawn again until the rig's rail can hold the ball (``can_levitate``):
    a rig that cannot records no flight."""
    truth, rate, duration = random_truth(rng)
    while not can_levitate(truth):
        truth, rate, duration = random_truth(rng)
    return truth, rate, duration


def random_truth(rng: np.random.Generator) -> tuple[dict, float, float]:
    """Issue #36's random rig: K_m ×0.7–2.0, R_c 6–16 Ω, L_c ×0.7–1.4, sensor gain ×0.97–1.03,
    offset ±0.3 mm, a 0–3 ms delay; at 1 kHz or 500 Hz, 5–15 s.  Returns (truth, rate [Hz], duration [s])."""
    rate = float(rng.choice([1000.0, 500.0]))
    delay_samples = int(rng.integers(0, math.floor(3e-3 * rate + 1e-9) + 1))  # whole samples within 3 ms
    truth = {
        "km": KM * rng.uniform(0.7, 2.0),
        "coil_resistance_ohm": rng.uniform(6.0, 16.0),
        "inductance_H": L * rng.uniform(0.7, 1.4),
        "sensor_gain_mm_per_V": K_READOUT * 1e3 * rng.uniform(0.97, 1.03),
        "sensor_offset_mm": rng.uniform(-0.3, 0.3),
        "delay_ms": delay_samples * 1e3 / rate,
    }
    return truth, rate, float(rng.uniform(5.0, 15.0))
