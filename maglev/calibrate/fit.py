"""``calibrate``: every step of the fit in turn, and what it found, ``Calibration``.

In order: the delay from the current loop (``delay``); the fitted part (all but the last
``holdout_fraction`` before the final rest on the post) cut into windows (``windows``), the
seeds and the samples resting on the post outside the held-out span (``seeds``); the
multiple-shooting fit (``shooting``), whitened by σ_x = 10 µm and σ_I = 2 mA, then σ_x and σ_I
set to the residuals' RMS per channel and the fit repeated; the intervals, the drift's score
test and the K_m/M confound at the optimum (``uncertainty``); the held-out score
(``validation``); the rung of the plant's ladder the recording needs (``ladder``: the ideal law,
or it and the one term beyond it the data call for, refitted); the verdict against the sensor's
noise floor and the ladder (``verdict``).
The twin runs inside ``twin.warnings.captured_warnings``: MuJoCo's warnings are counted into
the result, never written to ``MUJOCO_LOG.TXT``.  Every option that cannot be honoured is a
``ConfigError`` naming it.

K_m and M enter the motion only as K_m/M, so one of them must be held: the default
(``DEFAULT_FIT``) fits K_m with M at the model's value (a user weighs the ball:
``fixed={"mass_kg": …}``), and asking for both is an error.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maglev.calibrate.constants import DRIFT_NAME, LADDER_NAMES, LINEAR, QUANTITIES, Constants, nominal_constants
from maglev.calibrate.delay import DelayFit, fit_delay
from maglev.calibrate.ladder import Ladder, climb, unidentified_notes, verdict_text, widened
from maglev.calibrate.plausibility import SENSOR_TOLERANCE_M
from maglev.calibrate.recording import Recording, RecordingError
from maglev.calibrate.seeds import resting_samples, seed_constants
from maglev.calibrate.shooting import Shooting, post_level_gap_m, solve
from maglev.calibrate.uncertainty import confound_at, drift_test, uncertainty_at
from maglev.calibrate.validation import ESTIMATE_S, Validation, predict_held_out, validate
from maglev.calibrate.verdict import Verdict, drift_note, verdict
from maglev.calibrate.windows import DEFAULT_WINDOW_S, MAX_GROWTH, TwinBatch, make_windows, near_magnet_gap_m
from maglev.request import FieldError, literal, names_list, real_number
from maglev.sim.errors import ConfigError
from maglev.sim.fields import nominal_params
from maglev.sim.runner import finite_or_none
from maglev.twin.warnings import captured_warnings

#: The default fit: everything but the ball's mass (K_m/M is all the motion sees).
DEFAULT_FIT = ("km", "coil_resistance_ohm", "inductance_H", "sensor_gain_mm_per_V", "sensor_offset_mm", "delay_ms")
#: What ``fit`` may name: the constants, and a linear drift of the sensor's offset [mm/s].
FITTABLE = (*QUANTITIES, DRIFT_NAME)
#: Every fitted name's unit.
UNITS = {name: unit for name, (unit, _) in QUANTITIES.items()} | {DRIFT_NAME: "mm/s"}
#: The delay is found when the best whole delay fits the current loop's law this much better than the next.
DELAY_DISTINCT = 1.1
#: At most this many windows are fitted by default, evenly spread over the fitted part (a note
#: says so): a recording of any length calibrates in bounded time (300 windows of 60 ms: 18 s of
#: data, about a minute on two cores).
MAX_WINDOWS = 300
#: A constant held (``fixed``) lies within this factor of the model's value (the offset within
#: ``SENSOR_TOLERANCE_M``): beyond it the twin is no longer the rig (L_c = 1e-30 H is no coil).
FIXED_FACTOR = 10.0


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
    verdict: Verdict
    mujoco_warnings: int
    drift_origin_s: float
    diagnostics: dict[str, Any]
    ladder: Ladder | None
    residual_time_s: np.ndarray = field(repr=False)
    residual_gap_m: np.ndarray = field(repr=False)
    residual_current_A: np.ndarray = field(repr=False)

    @property
    def fitted_constants(self) -> tuple[str, ...]:
        """The fitted constants of the twin: ``fitted`` without the delay."""
        return tuple(name for name in self.fitted if name != "delay_ms")

    def narrow_ci95(self, name: str) -> float | None:
        """``name``'s interval with the terms the recording cannot identify off, where the
        reported one is wider by their moves (``ladder.widened``); None where it is not."""
        narrow = self.diagnostics.get("ci95_assuming_unidentified_off", {}).get(name)
        return narrow if narrow is not None and name in self.ci95 and self.ci95[name] > 1.01 * narrow else None

    def constant_lines(self) -> list[str]:
        """One line per fitted value: value, unit, 95 % half-width, change from the model."""
        lines = []
        for name in self.fitted:
            unit, value, nominal = UNITS[name], self.values[name], self.nominal[name]
            if name == "delay_ms":
                spread = f" (resolution {1e3 / self.rate_hz:g} ms)"
            else:
                spread = f" ± {self.ci95[name]:.3g}" if name in self.ci95 else ""
                if (narrow := self.narrow_ci95(name)) is not None:
                    spread += f" (± {narrow:.3g} with the unidentified terms off)"
            if name in LINEAR or name == "delay_ms":
                change = f" ({value - nominal:+.4g} {unit} from the model's {nominal:.5g})"
            else:
                change = f" ({(value / nominal - 1) * 100:+.2f} % from the model's {nominal:.5g})"
            shown = f"{value:.6g} {unit}{spread}" if name == "delay_ms" else f"{value:.6g}{spread} {unit}"  # ± x unit
            lines.append(f"{name:<29}{shown}{change}")
        return lines

    def verdict_lines(self) -> list[str]:
        """The fit's verdict, then every note: the same text in ``results.md`` and on the terminal."""
        v = self.validation
        return [
            self.verdict.text,
            f"Held out {v.start_s:.3f}–{v.end_s:.3f} s (every sample): gap NRMSE {v.nrmse_gap:.3f} "
            f"(the model's constants: {v.nominal_nrmse_gap:.3f}), current {v.nrmse_current:.3f} "
            f"({v.nominal_nrmse_current:.3f}).",
            *self.notes,
        ]

    def summary_text(self) -> str:
        """For a terminal: the constants with their intervals, the verdict and every note."""
        lines = [f"{self.recording}: {self.duration_s:.3f} s at {self.rate_hz:g} Hz, {self.windows} windows"]
        lines += [f"  {line}" for line in self.constant_lines()]
        lines += [f"  - {line}" for line in self.verdict_lines()]
        return "\n".join(lines)

    def summary(self) -> dict:
        """Everything but the arrays, JSON-ready."""
        out = {
            "recording": self.recording,
            "columns": list(self.columns),
            "rate_hz": self.rate_hz,
            "duration_s": self.duration_s,
            "samples": self.samples,
            "fitted": list(self.fitted),
            "held": self.held,
            "values": self.values,
            "nominal": self.nominal,
            "ci95": self.ci95,
            "std": self.std,
            "units": {name: UNITS[name] for name in self.values},
            "correlation": {"names": list(self.fitted_constants), "matrix": self.correlation.tolist()},
            "confound": self.confound,
            "sigma_gap_um": self.sigma_gap_m * 1e6,
            "sigma_current_mA": self.sigma_current_A * 1e3,
            "noise_variance_ratio": self.noise_variance_ratio,
            "degrees_of_freedom": self.degrees_of_freedom,
            "windows": self.windows,
            "airborne_windows": self.airborne_windows,
            "window_s": self.window_s,
            "resting_samples": self.resting_samples,
            "fit_end_s": self.fit_end_s,
            "holdout_fraction": self.holdout_fraction,
            "evaluations": self.evaluations,
            "rollouts": self.rollouts,
            "wall_time_s": self.wall_time_s,
            "notes": list(self.notes),
            "verdict": {
                "fits": self.verdict.fits,
                "gap_residual_over_floor": self.verdict.gap_ratio,
                "current_residual_over_floor": self.verdict.current_ratio,
                "drift_mm": self.verdict.drift_mm,
                "text": self.verdict.text,
            },
            "mujoco_warnings": self.mujoco_warnings,
            "diagnostics": self.diagnostics,
            "ladder": None if self.ladder is None else self.ladder.summary(),
        }
        v = self.validation
        out["validation"] = {
            k: getattr(v, k)
            for k in (
                "start_s",
                "end_s",
                "windows",
                "estimate_s",
                "horizon_s",
                "nrmse_gap",
                "nrmse_current",
                "nominal_nrmse_gap",
                "nominal_nrmse_current",
            )
        }
        if self.delay is not None:
            d = self.delay
            out["delay"] = {
                "samples": d.samples,
                "delay_ms": d.delay_ms,
                "kp_V_per_A": d.kp_V_per_A,
                "ki_V_per_A_s": d.ki_V_per_A_s,
                "rms_V": d.rms_V,
                "next_best_ratio": d.next_best_ratio,
                "used_samples": d.used_samples,
                "design_kp_V_per_A": d.design_kp_V_per_A,
                "design_ki_V_per_A_s": d.design_ki_V_per_A_s,
                "rms_by_delay_V": list(d.rms_by_delay_V),
            }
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


def _check_fit(
    fit: Sequence[str] | None, fixed: Mapping[str, float | str] | None, recording: Recording
) -> tuple[tuple[str, ...], dict[str, float], list[str]]:
    """The names to fit and the values to hold, checked (a ``FieldError`` naming ``fit`` or the
    entry of ``fixed``, as each front end names them); notes for the report."""
    notes = []
    explicit = fit is not None
    names = tuple(DEFAULT_FIT if fit is None else names_list(fit, "fit", "constants' names"))  # the request's rule
    unknown = [n for n in names if n not in FITTABLE]
    if unknown:
        unknown_text = literal(", ".join(map(str, unknown)))
        raise FieldError("fit", f"unknown constant(s) {unknown_text}; allowed: {', '.join(FITTABLE)}")
    if explicit and not names:
        raise FieldError("fit", f"no constant named; allowed: {', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise FieldError("fit", "a name appears twice", ",".join(names))
    if "km" in names and "mass_kg" in names:
        raise FieldError(
            "fit",
            "km and mass_kg together cannot be identified: the motion depends on K_m/M only "
            "(and the equilibrium current on √(2·M·g/K_m)); fit one and hold the other at a measured "
            "value (the ball weighed: mass_kg in {fixed})",
        )
    nominal = nominal_constants().as_dict()
    held = {}
    for name, value in dict(fixed or {}).items():
        if name not in nominal:
            raise FieldError("fixed", f"cannot be held; allowed: {', '.join(nominal)}", key=name)
        if name in names:
            raise FieldError(
                "fixed", f"{literal(name)} is also in {{fit}}; a constant is either fitted or held", key=name
            )
        unit = QUANTITIES[name][0]
        value = real_number(value, "fixed", unit=unit, key=name)  # the request's check, for a direct caller
        model = nominal[name]
        if name == "sensor_offset_mm":
            limit = SENSOR_TOLERANCE_M * 1e3
            if abs(value) > limit:
                raise FieldError("fixed", f"must be within ±{limit:g} mm (a sensor's offset)", value, key=name)
        elif not model / FIXED_FACTOR <= value <= model * FIXED_FACTOR:
            raise FieldError(
                "fixed",
                f"must be within {model / FIXED_FACTOR:.4g}–{model * FIXED_FACTOR:.4g} {unit}, a factor "
                f"{FIXED_FACTOR:g} of the model's {model:.5g}",
                value,
                key=name,
            )
        held[name] = float(value)
    if "delay_ms" in names and recording.current_cmd_A is None:
        if explicit:
            raise RecordingError(
                f"{Path(recording.source).name}: the fit asks for delay_ms, but the recording has no "
                "current_cmd_A column: the delay is observable only with the current command"
            )
        names = tuple(n for n in names if n != "delay_ms")
        notes.append(
            "delay_ms not fitted: the recording has no current_cmd_A column, so the delay between the "
            "current command and the current loop is not observable."
        )
    return names, held, notes


def _progress(enabled: bool, total: int):
    """A tqdm bar on stderr, if ``enabled`` (the command line enables it on a terminal only)."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc="calibrate",
        unit="stage",
        file=sys.stderr,
        leave=False,
        disable=not enabled,
    )


def calibrate(
    recording: Recording,
    fit: Sequence[str] | None = None,
    fixed: Mapping[str, float | str] | None = None,
    *,
    window_s: float = DEFAULT_WINDOW_S,
    holdout_fraction: float = 0.2,
    max_windows: int | None = MAX_WINDOWS,
    progress: bool = True,
    nthread: int | None = None,
    ladder: bool = True,
) -> Calibration:
    """Fit the twin's constants to ``recording`` by multiple shooting (``maglev.calibrate``).

    Parameters
    ----------
    recording : from ``load_recording``.
    fit : names from ``QUANTITIES`` (default ``DEFAULT_FIT``: all but ``mass_kg``).
    fixed : values to hold instead of the model's, in ``QUANTITIES`` units (a weighed ball:
        ``{"mass_kg": 0.0712}``).
    window_s : the shooting windows' length [s].
    holdout_fraction : the last part of the recording, kept out of the fit for validation.
    max_windows : at most this many windows (evenly spread) in the fit (None: all; a note says
        when some are left out).
    progress : a progress bar on stderr, when it is a terminal.
    nthread : rollout threads (None: the cores this process may use, at most 8).
    ladder : after the ideal law, score the ladder's terms and fit the rung the recording needs
        (``maglev.calibrate.ladder``); only when ``fit`` names none of them itself.
    """
    started = time.perf_counter()
    names, fixed, notes = _check_fit(fit, fixed, recording)
    stop = final_rest_start(recording, nominal_constants().replace(**fixed))
    length, n_fit, estimate = _check_split(recording, window_s, holdout_fraction, stop)
    stop = min(len(recording), max(stop, n_fit + length))
    with captured_warnings() as warnings:
        climbing = ladder and not set(names) & set(LADDER_NAMES)
        found = _fit(
            recording, names, fixed, notes, length, (n_fit, stop), estimate, max_windows, progress, nthread, climbing
        )
    if warnings.count:
        found["notes"].append(
            f"MuJoCo warned {warnings.count} time(s) while the twin ran (first: {warnings.messages[0]!r}): "
            "some windows went unstable; the fit may not be trustworthy."
        )
    found["notes"] = tuple(found["notes"])
    return Calibration(
        **found,
        held=_held_reasons(found["fitted"], fixed, recording, climbing),
        window_s=length / recording.rate_hz,
        fit_end_s=n_fit / recording.rate_hz,
        holdout_fraction=holdout_fraction,
        recording=recording.source,
        columns=recording.columns,
        rate_hz=recording.rate_hz,
        duration_s=recording.duration_s,
        samples=len(recording),
        wall_time_s=time.perf_counter() - started,
        mujoco_warnings=warnings.count,
    )


def _fit(recording, names, fixed, notes, length, split, estimate, max_windows, progress, nthread, climbing) -> dict:
    """The steps of ``calibrate``: what it found, as ``Calibration``'s fields.  ``split`` is
    (n_fit, stop): windows fitted in [0, n_fit), held out [n_fit, stop), resting after stop."""
    n_fit, stop = split
    nominal = nominal_constants()
    held_constants = nominal.replace(**fixed)  # the model's, with the user's values where given
    constants_fitted = tuple(name for name in names if name != "delay_ms")  # the drift among them
    params = nominal_params()
    window_s = length / recording.rate_hz
    with _progress(progress, 5 + ("delay_ms" in names)) as bar:
        delay = None
        if "delay_ms" in names:
            bar.set_description("calibrate: delay")
            delay = fit_delay(recording)
            if not delay.rms_V > 0 or delay.next_best_ratio < DELAY_DISTINCT:
                notes.append(
                    f"delay_ms not fitted: no delay fits the current loop's law better than the next "
                    f"(×{delay.next_best_ratio:.3g}, {delay.used_samples} samples inside the rail): the loop is "
                    "mostly at its rail, and the delay is not observable."
                )
                delay, names = None, tuple(n for n in names if n != "delay_ms")
            bar.update()
        bar.set_description("calibrate: seeds")
        # the post's reading: where the recorded gap rests, else the held sensor's reading of T_b
        resting = resting_samples(recording, held_constants.km, held_constants.mass_kg, params.gravity_m_s2)
        level = (
            float(np.median(recording.gap_meas_m[resting]))
            if resting.size
            else float(held_constants.measured_gap_m(post_level_gap_m()))
        )
        windows = make_windows(recording, 0, n_fit, length, max_windows, post_level_m=level)
        near = 0 if windows.near_magnet is None else int(windows.near_magnet.sum())
        if near:
            notes.append(
                f"{near} window(s) with the ball within {near_magnet_gap_m(window_s) * 1e3:.2g} mm of the magnet "
                "(a launch's transient) are fitted for their current only: there the ball's unstable time "
                f"constant is under a {MAX_GROWTH:g}th of a window, and a window's estimated start cannot "
                "predict its motion."
            )
        every = max(0, (n_fit - length) // length + 1)
        if len(windows) < every:
            notes.append(
                f"The fitted part holds {every} windows of {window_s * 1e3:g} ms; {len(windows)}, evenly spread, are "
                f"fitted (max_windows = {max_windows}), so that a long recording calibrates in bounded time."
            )
        if not windows.airborne.any():
            raise RecordingError(
                f"{Path(recording.source).name}: the ball is airborne in none of the "
                f"{window_s * 1e3:g} ms windows of the fitted part (0–{n_fit / recording.rate_hz:.3g} s): "
                "there is no motion to identify"
                + (
                    f" ({int(windows.near_magnet.sum())} flew within {near_magnet_gap_m(window_s) * 1e3:.2g} mm of "
                    "the magnet, too near for a window's motion to be predicted)"
                    if windows.near_magnet is not None and windows.near_magnet.any()
                    else ""
                )
            )
        start = seed_constants(recording, windows, constants_fitted, held_constants)
        post = resting_samples(recording, start.km, start.mass_kg, params.gravity_m_s2)
        post = post[(post < n_fit) | (post >= stop)]  # the held-out span is held out whole, resting or not
        if stop < len(recording):
            notes.append(
                f"The ball rests on the post from {stop / recording.rate_hz:.3f} s to the end: those samples are "
                "fitted (they pin the sensor's offset), and the held-out span ends there."
            )
        if post.size == 0 and "sensor_offset_mm" in constants_fitted:
            notes.append(
                "No samples with the ball resting on the post in the fitted part: the sensor's offset and gain "
                "are then separated from K_m by the motion alone, which the correlations show to be weak. "
                "Record from the post, or hold the offset (--fix sensor_offset_mm=...)."
            )
        bar.update()
        evaluations = [0]

        def count(cost: float) -> None:
            evaluations[0] += 1
            bar.set_postfix(evaluations=evaluations[0], cost=f"{cost:.4g}", refresh=False)

        with TwinBatch(recording, windows, nthread) as batch:
            problem = Shooting(recording, batch, constants_fitted, held_constants, 1e-5, 2e-3, post)
            bar.set_description(f"calibrate: fit, {len(windows)} windows")
            z, _ = solve(problem, problem.guess(start), count)
            bar.update()
            bar.set_description("calibrate: reweighted fit")
            problem.sigma = problem.channel_rms(z)  # whiten each channel by its residual
            z, result = solve(problem, z, count)
            problem.sigma = problem.channel_rms(z)
            if result is not None and result.status <= 0:
                notes.append(f"The fit stopped at its evaluation limit ({result.nfev}) before converging.")
            bar.update()
            bar.set_description("calibrate: uncertainty")
            uncertainty = uncertainty_at(problem, z)
            rungs = None
            if climbing:
                bar.set_description("calibrate: the ladder")

                def holdout(candidate: Shooting, zc: np.ndarray) -> float:
                    constants = candidate.constants(zc[: candidate.p])
                    drift = (candidate.drift(zc), candidate.mid_time_s)
                    return predict_held_out(
                        recording, constants, n_fit, length, estimate, candidate.sigma, nthread, drift, stop
                    ).nrmse_gap

                floor_fits = verdict(problem.sigma[0], problem.sigma[1], 0.0, 0.0, 1.0).fits
                rungs, problem, z = climb(
                    problem, z, uncertainty["inflation"], holdout, tuple(fixed), count, fit_rungs=floor_fits
                )
                if problem.p > len(constants_fitted):  # a rung: reweighted as the ideal fit was
                    problem.sigma = problem.channel_rms(z)
                    z, _ = solve(problem, z, count)
                    problem.sigma = problem.channel_rms(z)
                    names = (*names, problem.names[-1])
                    constants_fitted = (*constants_fitted, problem.names[-1])
                    uncertainty = uncertainty_at(problem, z)
                notes.extend(unidentified_notes(rungs))
                # the intervals widened by what a term the recording cannot see would move; the
                # standard deviations (and the correlations) stay the fit's own, statistical ones
                ci95 = widened(rungs, uncertainty["ci95"], problem.constants(z[: problem.p]).as_dict())
                uncertainty = uncertainty | {"ci95": ci95, "ci95_assuming": uncertainty["ci95"]}
            confound = confound_at(problem, z, constants_fitted)
            drift = drift_test(problem, z, uncertainty["inflation"])
            residual_time, residual_gap, residual_current = problem.residual_series(z)
            rollouts = batch.rollouts
            bar.update()
        calibrated = problem.constants(z[: problem.p])
        bar.set_description("calibrate: validation")
        drift_fitted = (problem.drift(z), problem.mid_time_s)
        validation, validation_rollouts = validate(
            recording, calibrated, held_constants, (n_fit, stop), length, estimate, problem.sigma, nthread, drift_fitted
        )
        bar.update()
    ladder_text = verdict_text(rungs, uncertainty["ci95"]) if rungs is not None else None
    found = verdict(
        problem.sigma[0],
        problem.sigma[1],
        *drift,
        n_fit / recording.rate_hz,
        ladder_text,
        ladder_fits=rungs is None or not rungs.ambiguous,
    )
    if found.drift_mm is not None and DRIFT_NAME not in names:
        notes.append(drift_note(found.drift_mm, n_fit / recording.rate_hz))
    if uncertainty["inflation"] > 1.5:
        notes.append(
            f"The residuals are correlated (lag-1 autocorrelation {uncertainty['lag1_gap']:.2f} in the gap, "
            f"{uncertainty['lag1_current']:.2f} in the current): the intervals count "
            f"{1 / uncertainty['inflation']:.2g} of the samples as independent."
        )
    values = calibrated.as_dict() | {"delay_ms": delay.delay_ms if delay is not None else 0.0}
    nominal_values = nominal.as_dict() | {"delay_ms": 0.0}
    if DRIFT_NAME in names:
        values[DRIFT_NAME], nominal_values[DRIFT_NAME] = drift_fitted[0], 0.0
    return dict(
        values=values,
        nominal=nominal_values,
        fitted=names,
        ci95=uncertainty["ci95"],
        std=uncertainty["std"],
        correlation=uncertainty["correlation"],
        confound=confound,
        delay=delay,
        validation=validation,
        sigma_gap_m=problem.sigma[0],
        sigma_current_A=problem.sigma[1],
        noise_variance_ratio=uncertainty["s2"],
        degrees_of_freedom=uncertainty["dof"],
        windows=len(windows),
        airborne_windows=int(windows.airborne.sum()),
        resting_samples=int(post.size),
        evaluations=evaluations[0],
        rollouts=rollouts + validation_rollouts,
        notes=notes,
        verdict=found,
        drift_origin_s=problem.mid_time_s,
        diagnostics={
            "variance_inflation": uncertainty["inflation"],
            "drift_mm_per_s": drift[0],
            "drift_t": drift[1],
            "lag1_autocorrelation_gap": uncertainty["lag1_gap"],
            "lag1_autocorrelation_current": uncertainty["lag1_current"],
            "bootstrap_blocks": uncertainty["blocks"],
            "ci95_classical": uncertainty["ci95_classical"],
            "ci95_bootstrap": uncertainty["ci95_bootstrap"],
            # the intervals before the moves of the terms the recording cannot identify (ladder.widened)
            "ci95_assuming_unidentified_off": uncertainty.get("ci95_assuming", uncertainty["ci95"]),
        },
        residual_time_s=residual_time,
        residual_gap_m=residual_gap,
        residual_current_A=residual_current,
        ladder=rungs,
    )


def final_rest_start(recording: Recording, held: Constants) -> int:
    """The first sample of the stretch at the recording's end with the ball resting on the post
    (``len(recording)`` if it does not end resting): the session's put-down."""
    params = nominal_params()
    resting = resting_samples(recording, held.km, held.mass_kg, params.gravity_m_s2)
    n = len(recording)
    if resting.size == 0 or resting[-1] != n - 1:
        return n
    breaks = np.flatnonzero(np.diff(resting) != 1)
    return int(resting[breaks[-1] + 1]) if breaks.size else int(resting[0])


def _check_split(recording: Recording, window_s: float, holdout_fraction: float, stop: int) -> tuple[int, int, int]:
    """(window length, samples fitted, samples of a held-out window's state estimate), checked.

    The held-out span is the ``holdout_fraction`` of the recording that ends at ``stop``, the
    start of the final rest on the post: a run put down at the end keeps its resting samples
    in the fit, where they pin the sensor's offset, and the held-out span is held out whole."""
    if not (isinstance(holdout_fraction, (int, float)) and 0 < holdout_fraction < 0.9):
        raise ConfigError(f"holdout_fraction = {holdout_fraction!r}: must be in (0, 0.9)")
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s)):
        raise ConfigError(f"window_s = {window_s!r}: must be a number of seconds")
    length = int(round(window_s * recording.rate_hz))
    estimate = int(round(ESTIMATE_S * recording.rate_hz))
    if length <= estimate + 2:
        raise ConfigError(
            f"window_s = {window_s!r} s: must be longer than the {ESTIMATE_S * 1e3:g} ms a held-out "
            f"window's state is estimated from, by at least 3 samples"
        )
    held_out = len(recording) - int(round(len(recording) * (1 - holdout_fraction)))
    if held_out < length:
        raise RecordingError(
            f"{Path(recording.source).name}: the held-out part "
            f"({held_out / recording.rate_hz:.3g} s) must hold at least one {window_s * 1e3:g} ms window"
        )
    n_fit = stop - held_out
    if n_fit < 3 * length:
        n_fit = int(round(len(recording) * (1 - holdout_fraction)))  # too little flight before the rest
    return length, n_fit, estimate


def _held_reasons(
    names: Sequence[str], fixed: Mapping[str, float], recording: Recording, climbing: bool
) -> dict[str, str]:
    """Why each quantity not fitted has the value it has."""
    held = {}
    for name in QUANTITIES:
        if name in names:
            continue
        if name in fixed:
            held[name] = "held at the value given (fixed)"
        elif name in ("mass_kg", "km") and ({"km", "mass_kg"} & set(names)):
            held[name] = "held at the model's value: the motion depends on K_m/M only (weigh the ball to set M)"
        elif name in LADDER_NAMES:
            held[name] = "off, the ideal law's" + (
                ": the recording does not call for it (the ladder)" if climbing else ""
            )
        elif name == "delay_ms":
            held[name] = "not fitted" + (
                ": no current_cmd_A in the recording" if recording.current_cmd_A is None else ""
            )
        else:
            held[name] = "held at the model's value (not in fit)"
    return held
