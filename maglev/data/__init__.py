"""Data shipped with the twin: an example recording, for calibrating without a rig.

``example-recording.csv`` (``EXAMPLE_RECORDING``) is **made by the twin, not by a rig**: the
servo scenario (eq. 37 from the post) under the PIV, 6 s at 1 kHz, on a plant whose constants
are not the model's (``EXAMPLE_TRUTH``), with 2 ms of delay on the current command and the
sensor's noise (σ = 5 µm) and 12-bit ADC.  It is the log a lab would take on its rig, in the
columns and units ``maglev calibrate`` reads (``docs/calibration.md``):

    time_s [s], gap_meas_mm [mm] (the sensor's reading), current_A [A] (the measured coil
    current, through its ADC), voltage_V [V] (the amplifier's), current_cmd_A [A] (the
    position controller's command), ref_mm [mm] (the reference)

rounded to 1 µs, 1 nm, 1 µA and 10 µV.  ``python -m maglev.data`` makes it again
(the command it runs is ``EXAMPLE_COMMAND``), so ``maglev calibrate`` on it recovers
``EXAMPLE_TRUTH`` within its intervals (``docs/tutorials/lab.ipynb`` shows it).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: the constants the example recording was made with (run settings: units in the names)
EXAMPLE_TRUTH = {
    "km": 7.0e-5,  # N·m²/A² (the model's 6.53e-5)
    "coil_resistance_ohm": 9.0,  # Ω (10)
    "sensor_gain_mm_per_V": 2.9,  # mm/V (2.83)
    "sensor_offset_mm": 0.3,  # mm (0)
    "delay_ms": 2.0,  # ms, on the current command (0)
}
#: the ``maglev run`` that made it (its trace.csv, the columns above taken, current_A measured)
EXAMPLE_COMMAND = "maglev run servo --controller piv --duration 6 --seed 38 " + " ".join(
    f"--set {name}={value!r}" for name, value in EXAMPLE_TRUTH.items()
)


def example_recording() -> Path:
    """The example recording's path (``maglev calibrate`` takes it as it is)."""
    return Path(str(files(__name__) / "example-recording.csv"))


EXAMPLE_RECORDING = example_recording()
