"""Calibrate the twin to a rig: fit the plant's constants from a recorded run (issue #14).

The model fitted is the twin itself: ``models/maglev.xml`` with its electromagnet plugin,
compiled by ``twin.load_model(**constants)`` and stepped by MuJoCo (``mujoco.rollout``), with
the position sensor's gain and offset applied to the simulated gap as ``twin.sensor`` states:

    L_c·dI/dt = V − (R_c + R_s)·I,   M·ẍ_b = M·g − K_m·I²/(2·x_b²)            (the plugin)
    x̂_meas   = T_b − (K_r/K_s)·(T_b − x_b − x_o)                            (the sensor)

V is the recorded amplifier voltage, held over each sample; K_s the sensor's gain, x_o its
offset, K_r = 2.83 mm/V the gain the rig's software reads it with; R_s = 1 Ω, the sense
resistor, is held (only R_c + R_s enters the coil, and R_s also scales the current reading).

The constants are fitted by multiple shooting: the recording cut into 60 ms windows, each
started from its own estimated state, all run as one batch of the twin, the constants found
by least squares with the windows' states projected out.  The delay on the current command
is found apart, from the current loop's law; the last part of the recording is held out and
predicted.  One module a step, in the order ``calibrate`` runs them (each docstring has the
equations and choices of its step):

- ``recording``: a rig's run read from CSV or QUARC's ``.mat``, checked, in SI units;
- ``plausibility``: each column against the plant's limits (travel, ADC reach, 0–3 A, the rail,
  the unstable time constant), before any fit, naming the likely unit mistake;
- ``delay``: the transport delay on the current command, from the PI current loop's law;
- ``seeds``: where the fit starts, and the samples with the ball resting on the post;
- ``windows``: the shooting windows, and the twin run over all of them as one batch;
- ``shooting``: the multiple-shooting residual, its Jacobian and the solver;
- ``uncertainty``: intervals and correlations at the optimum (the residuals' autocorrelation,
  a bootstrap over blocks of windows), the score test for a drift, what K_m and M share;
- ``verdict``: does the model fit (the residual against the sensor's noise floor), and a drift;
- ``validation``: the held-out prediction and its NRMSE, calibrated against nominal;
- ``ladder``: which rung of the plant's ladder the recording needs (score tests of the terms
  beyond the ideal law, the called-for rungs refitted, likelihood ratio against the BIC's price);
- ``fit``: ``calibrate``, which runs the steps, and its result ``Calibration``;
- ``report``: ``results.md``, ``calibration.json``, ``calibrated.toml`` and the figures;
- ``command``: ``maglev calibrate RECORDING``, load, calibrate and write;

and ``constants``: what can be fitted, and the sensor's equation at a set of constants.
"""

from maglev.calibrate.command import calibrate_command
from maglev.calibrate.constants import (
    PLANT_NAMES,
    QUANTITIES,
    SENSOR_NAMES,
    measured_gap_m,
    nominal_constants,
    true_gap_m,
)
from maglev.calibrate.fit import DEFAULT_FIT, FITTABLE, Calibration, calibrate
from maglev.calibrate.recording import Recording, RecordingError, load_recording
from maglev.calibrate.report import OUTPUT_FILES, write_calibration
from maglev.calibrate.validation import predict_held_out
from maglev.calibrate.windows import TwinBatch, Windows

__all__ = [
    "DEFAULT_FIT",
    "FITTABLE",
    "OUTPUT_FILES",
    "PLANT_NAMES",
    "QUANTITIES",
    "SENSOR_NAMES",
    "Calibration",
    "Recording",
    "RecordingError",
    "TwinBatch",
    "Windows",
    "calibrate",
    "calibrate_command",
    "load_recording",
    "measured_gap_m",
    "nominal_constants",
    "predict_held_out",
    "true_gap_m",
    "write_calibration",
]
