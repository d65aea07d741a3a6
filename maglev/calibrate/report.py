"""A calibration's outputs: ``results.md``, ``calibration.json``, ``calibrated.toml``, the figures.

``calibrated.toml`` holds flat keys the run configuration takes (the fitted constants, and
those held at a value other than the model's), each with its unit and 95 % half-width in a
comment; ``results.md`` every number with its unit.  ``write_calibration`` renders everything
first and writes all of it or nothing.
"""

from __future__ import annotations

import datetime
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from maglev.calibrate.constants import DRIFT_NAME, LADDER_NAMES, LINEAR, QUANTITIES
from maglev.calibrate.fit import Calibration
from maglev.calibrate.ladder import WORDS
from maglev.outputs import save_figure_atomic, write_json_atomic, write_text_atomic
from maglev.sim.fields import nominal_params
from maglev.twin.sensor import SensorParams

#: Files ``write_calibration`` writes.
OUTPUT_FILES = ("results.md", "calibration.json", "calibrated.toml", "residuals.png", "validation.png", "delay.png")


def write_calibration(calibration: Calibration, out_dir: Path | str) -> list[Path]:
    """results.md, calibration.json, calibrated.toml and the figures, all or none.

    Everything is rendered first and written to a staging directory beside ``out_dir``; only
    then are the files renamed into ``out_dir`` (each rename atomic), so an error leaves
    ``out_dir`` as it was.  Returns the paths written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir}: exists and is not a directory")
    texts = {"results.md": results_markdown(calibration), "calibrated.toml": calibrated_toml(calibration)}
    figures = {"residuals.png": residual_figure(calibration), "validation.png": validation_figure(calibration)}
    if calibration.delay is not None:
        figures["delay.png"] = delay_figure(calibration)
    created = [parent for parent in reversed(out_dir.absolute().parents) if not parent.exists()]
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        for name, text in texts.items():
            write_text_atomic(staging / name, text)
        write_json_atomic(staging / "calibration.json", calibration.summary())
        for name, figure in figures.items():
            save_figure_atomic(figure, staging / name, dpi=110)
        out_dir.mkdir(exist_ok=True)
        written = []
        for path in sorted(staging.iterdir()):
            os.replace(path, out_dir / path.name)
            written.append(out_dir / path.name)
        return written
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for parent in reversed(created):  # the directories made for the outputs, innermost first
            try:
                parent.rmdir()
            except OSError:
                break
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


# -- calibrated.toml


#: How a value is written in calibrated.toml and results.md.
def _number(value: float) -> str:
    return repr(float(value))


def calibrated_toml(calibration: Calibration) -> str:
    """Flat keys the run configuration takes: the fitted constants, and those held at a value
    other than the model's (the fit depends on them); comments say where they came from."""
    c = calibration
    lines = [
        f"# Constants of the MAGLEV twin calibrated by maglev calibrate from {Path(c.recording).name}",
        f"# ({c.duration_s:.3f} s at {c.rate_hz:g} Hz) on {datetime.date.today().isoformat()}; fitted: "
        f"{', '.join(c.fitted) or 'nothing'}.",
        "# Use: maglev run SCENARIO --config calibrated.toml.  Each value is followed by its unit and",
        "# its 95 % confidence half-width; see results.md beside this file.",
    ]
    keys = []
    for name in QUANTITIES:
        if name in c.fitted or name in c.held and c.held[name].startswith("held at the value given"):
            keys.append(name)
    rung = [name for name in LADDER_NAMES if name in c.fitted]
    lines.append(
        "# The plant's ladder (docs/plant.md): "
        + (f"the ideal law with {', '.join(rung)}." if rung else "the ideal law; every term beyond it is off.")
    )
    for name, why in c.held.items():
        if name not in keys and name not in LADDER_NAMES:
            value = c.values[name] if name in c.values else c.nominal[name]
            lines.append(f"# {name} = {_format(value)} {QUANTITIES[name][0]} not written: {why}.")
    if DRIFT_NAME in c.fitted:
        lines.append(
            f"# {DRIFT_NAME} = {_format(c.values[DRIFT_NAME])} mm/s (±{_format(c.ci95[DRIFT_NAME])}) not written: "
            f"the twin's sensor has no drift; sensor_offset_mm is its value at t = {c.drift_origin_s:.3f} s."
        )
    lines.append("")
    for name in keys:
        unit = QUANTITIES[name][0]
        if name == "delay_ms" and c.delay is not None:  # (delay_ms is a key only when it was fitted)
            note = f"{unit}, {c.delay.samples} sample(s) at {c.rate_hz:g} Hz (resolution one sample)"
        elif name in c.fitted:
            note = f"{unit}, ±{_format(c.ci95[name])}"
        else:
            note = f"{unit}, held (not fitted)"
        lines.append(f"{name} = {_number(c.values[name])}  # {note}")
    return "\n".join(lines) + "\n"


def _format(value: float, digits: int = 5) -> str:
    return f"{value:.{digits}g}"


# -- results.md


def _interval_and_change(c: Calibration, key: str) -> tuple[str, str]:
    """A fitted value's 95 % half-width and its change from the nominal, as text with units."""
    value, nominal = c.values[key], c.nominal[key]
    if key == "delay_ms":
        return f"resolution {1e3 / c.rate_hz:g} ms (one sample)", f"{value - nominal:+g} ms"
    if key == "sensor_offset_mm":
        return f"{c.ci95[key]:.2g} mm", f"{value - nominal:+.4f} mm"
    if key in LINEAR:  # the drift and the ladder's terms: off at zero (the exponent at 2), either sign
        unit = "mm/s" if key == DRIFT_NAME else QUANTITIES[key][0]
        return f"{c.ci95[key]:.2g} {unit}", f"{value - nominal:+.4g} {unit}"
    ci = c.ci95[key]
    shown = f"{_format(ci, 3)} {QUANTITIES[key][0]} ({ci / value * 100:.3f} %)"
    if (narrow := c.narrow_ci95(key)) is not None:
        shown += f"; {narrow / value * 100:.3f} % with the unidentified terms off"
    return shown, f"{(value / nominal - 1) * 100:+.3f} %"


def _ladder_section(c: Calibration) -> list[str]:
    """results.md's account of the ladder: every term's score test, the rungs fitted, the choice."""
    ladder = c.ladder
    assert ladder is not None
    out = [
        "## The plant's ladder",
        "",
        "Each term beyond the ideal law, scored at the ideal optimum (the step δ the residual asks of it and "
        "its t statistic; a rung is fitted beyond |t| = 5), and the rungs fitted: their likelihood ratio "
        f"against the information criterion's price ln N_eff = {ladder.bic_price:.3g} (a rung needs 10 more) "
        f"and their held-out gap NRMSE (the ideal law's: {ladder.ideal_holdout_nrmse_gap:.4f}); "
        "see `docs/calibration.md`.",
        "",
        "| term | score step δ | t | rung's LR | rung's value | held-out gap NRMSE |",
        "|---|---|---|---|---|---|",
    ]
    rungs = {r.name: r for r in ladder.rungs}
    for name, (step, t) in ladder.scores.items():
        unit = QUANTITIES[name][0]
        rung = rungs.get(name)
        fitted = (
            f"{rung.likelihood_ratio:.4g} | {_format(rung.value)} {unit} | {rung.holdout_nrmse_gap:.4f}"
            if rung
            else "— | — | —"
        )
        out.append(f"| {WORDS[name]} `{name}` | {_format(step, 3)} {unit} | {t:+.3g} | {fitted} |")
    choice = (
        f"Chosen: `{ladder.chosen}`."
        if ladder.chosen
        else f"Not told apart: {', '.join(f'`{n}`' for n in ladder.ambiguous)}."
        if ladder.ambiguous
        else "No term is called for: the ideal law stands."
    )
    return [*out, "", choice, ""]


def results_markdown(calibration: Calibration) -> str:
    """The report: every number with its unit."""
    c = calibration
    sensor = SensorParams()
    adc_gap_um = sensor.readout_m_per_V * sensor.lsb_V / math.sqrt(12) * 1e6
    adc_current_mA = sensor.lsb_V / nominal_params().sense_resistance_ohm / math.sqrt(12) * 1e3
    name = Path(c.recording).name
    out = [
        f"# Calibration of the twin to `{name}`",
        "",
        f"Recording: {c.duration_s:.3f} s at {c.rate_hz:g} Hz ({c.samples} samples).  Fitted: the first "
        f"{c.fit_end_s:.3f} s, in {c.windows} windows of {c.window_s * 1e3:g} ms ({c.airborne_windows} with the "
        f"ball airborne; the others give their current only) and {c.resting_samples} samples with the ball "
        f"resting on the post.  Held out: {c.validation.start_s:.3f}–{c.validation.end_s:.3f} s.  "
        f"{c.evaluations} evaluations, {c.rollouts} batched rollouts of the twin, {c.wall_time_s:.1f} s.  "
        f"Columns read: {', '.join(c.columns) or 'given in memory'}.",
        "",
        "Method: multiple shooting on the twin itself (`models/maglev.xml` and its plugin, stepped by "
        "`mujoco.rollout`), each window started from its own estimated state, constants by "
        "`scipy.optimize.least_squares` with the windows' states projected out; see `docs/calibration.md`.",
        "",
        "## Verdict",
        "",
        *[f"- {line}" for line in c.verdict_lines()],
        "",
        "## Constants",
        "",
        "| constant | unit | nominal | calibrated | 95 % interval (±) | change from nominal |",
        "|---|---|---|---|---|---|",
    ]
    for key in QUANTITIES:
        unit, what = QUANTITIES[key]
        value, nominal = c.values[key], c.nominal[key]
        if key in c.fitted:
            interval, change = _interval_and_change(c, key)
            out.append(
                f"| {what} `{key}` | {unit} | {_format(nominal)} | **{_format(value, 6)}** | {interval} | {change} |"
            )
        else:
            out.append(
                f"| {what} `{key}` | {unit} | {_format(nominal)} | {_format(value, 6)} (held) | — | {c.held[key]} |"
            )
    if DRIFT_NAME in c.fitted:
        interval, change = _interval_and_change(c, DRIFT_NAME)
        out.append(
            f"| the offset's drift, about t = {c.drift_origin_s:.3f} s `{DRIFT_NAME}` | mm/s | 0 | "
            f"**{_format(c.values[DRIFT_NAME], 6)}** | {interval} | {change} |"
        )
    diag = c.diagnostics
    out += [
        "",
        "The intervals are the larger of ±t₀.₉₇₅·σ from covariance = s²·(JᵀJ)⁻¹ at the optimum (the windows' "
        f"initial states eliminated; s² = {c.noise_variance_ratio:.3f} of the whitened residuals, "
        f"{c.degrees_of_freedom} degrees of freedom), widened by n/n_eff = {diag['variance_inflation']:.3g} for "
        f"the residuals' autocorrelation (lag 1: {diag['lag1_autocorrelation_gap']:.2f} in the gap, "
        f"{diag['lag1_autocorrelation_current']:.2f} in the current), and the 95 % spread of a bootstrap over "
        f"{diag['bootstrap_blocks']} blocks of windows; where the recording cannot identify a term of the plant's "
        "ladder (the notes name it), the interval adds what a rig's size of it would move the constant (the "
        "narrow one, with the term off, beside it).  Beyond that they describe the noise, not a model error: "
        "see the verdict.",
        "",
    ]
    if c.fitted_constants:
        out += [
            "## Correlations of the fitted constants",
            "",
            "| | " + " | ".join(f"`{k}`" for k in c.fitted_constants) + " |",
            "|---|" + "---|" * len(c.fitted_constants),
        ]
        for i, key in enumerate(c.fitted_constants):
            row = " | ".join(f"{c.correlation[i, j]:+.3f}" for j in range(len(c.fitted_constants)))
            out.append(f"| `{key}` | {row} |")
        out.append("")
    out += ["## What the data can separate", ""]
    if c.confound is not None:
        conf = c.confound
        held_name = "mass_kg" if "km" in c.fitted else "km"
        out.append(
            f"- **K_m and M**: with both free, their estimates would be correlated {conf['correlation']:+.6f} "
            f"(condition number of the information {conf['condition_number']:.2g}; its weakest direction is "
            f"δln K_m = {conf['weakest_direction_ln_km']:+.3f}, δln M = {conf['weakest_direction_ln_mass']:+.3f}, "
            "a change the data cannot see): the motion depends on "
            f"K_m/M only, identified here as {conf['ratio_km_per_kg']:.6g} N·m²/(A²·kg).  The fit holds "
            f"`{held_name}` at {_format(c.values[held_name])} {QUANTITIES[held_name][0]}; a ball 1 % heavier "
            "means a K_m 1 % larger."
        )
    pairs = []
    names = c.fitted_constants
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            pairs.append((abs(c.correlation[i, j]), names[i], names[j], c.correlation[i, j]))
    for value, a, b, signed in sorted(pairs, reverse=True)[:3]:
        if value > 0.3:
            out.append(f"- `{a}` and `{b}`: correlation {signed:+.3f}.")
    if c.resting_samples:
        out.append(
            f"- The sensor's offset is pinned by the {c.resting_samples} samples with the ball resting on the "
            "post (x_b = T_b there); its gain, and K_m, by the motion over the range of gaps flown."
        )
    out.append(
        "- The delay acts ahead of the recorded voltage, so it is found from the current loop alone and is "
        "independent of the plant's constants."
    )
    out.append("")
    if c.delay is not None:
        d = c.delay
        out += [
            "## Transport delay on the current command",
            "",
            f"{d.samples} sample(s) = {d.delay_ms:g} ms (resolution one sample, {1e3 / c.rate_hz:g} ms).  The PI "
            f"law ΔV[k] = K_p·Δe[k] + K_i·T·e[k−1] leaves {d.rms_V:.3g} V RMS at this delay and "
            f"{d.next_best_ratio:.3g} times that at the next best ({d.used_samples} samples inside the rail).  "
            f"Fitted K_p = {d.kp_V_per_A:.5g} V/A and K_i = {d.ki_V_per_A_s:.5g} V/(A·s), against the "
            f"design's {d.design_kp_V_per_A:.5g} V/A and {d.design_ki_V_per_A_s:.5g} V/(A·s) (`delay.png`).",
            "",
        ]
    if c.ladder is not None:
        out += _ladder_section(c)
    v = c.validation
    out += [
        "## Validation on the held-out segment",
        "",
        f"{v.windows} windows from {v.start_s:.3f} s to {v.end_s:.3f} s: each window's state is estimated from "
        f"its first {v.estimate_s * 1e3:g} ms, then the next {v.horizon_s * 1e3:g} ms are predicted.  "
        "NRMSE = ‖y − ŷ‖/‖y − ȳ‖ (0 is perfect; 1 is no better than the mean):",
        "",
        "| model | gap NRMSE | current NRMSE |",
        "|---|---|---|",
        f"| calibrated | {v.nrmse_gap:.4f} | {v.nrmse_current:.4f} |",
        f"| nominal (`models/maglev.xml`, Quanser's sensor) | {v.nominal_nrmse_gap:.4f} "
        f"| {v.nominal_nrmse_current:.4f} |",
        "",
        "`validation.png` shows the predictions.",
        "",
        "## Residuals",
        "",
        f"RMS over the fitted windows: gap {c.sigma_gap_m * 1e6:.3f} µm, current {c.sigma_current_A * 1e3:.4f} mA "
        f"(the 12-bit ADC's quantisation alone gives {adc_gap_um:.2f} µm and {adc_current_mA:.3f} mA).  "
        "`residuals.png` shows them against time.",
        "",
        "## Use",
        "",
        "```sh",
        "maglev run servo --config calibrated.toml",
        "```",
        "",
    ]
    return "\n".join(out)


# -- figures


def _figure(rows: int, height: float):
    from maglev.figures import new_figure

    figure = new_figure(figsize=(9, height))
    return figure, figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def residual_figure(calibration: Calibration):
    """Gap residual [µm] and current residual [mA] of the fitted windows against time [s]."""
    c = calibration
    figure, (gap, current) = _figure(2, 6)
    gap.plot(c.residual_time_s, c.residual_gap_m * 1e6, ".", ms=1.5, color="C0")
    gap.set_ylabel("gap residual x̂_meas − x_meas [µm]")
    gap.set_title(
        f"Residuals of the calibrated twin, {Path(c.recording).name} "
        f"(RMS {c.sigma_gap_m * 1e6:.2f} µm, {c.sigma_current_A * 1e3:.3f} mA)"
    )
    current.plot(c.residual_time_s, c.residual_current_A * 1e3, ".", ms=1.5, color="C1")
    current.set_ylabel("current residual Î − I_meas [mA]")
    current.set_xlabel("time t [s]")
    for ax in (gap, current):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    return figure


def validation_figure(calibration: Calibration):
    """Held-out windows: measured and predicted gap [mm] and current [A] against time [s]."""
    v = calibration.validation
    figure, (gap, current) = _figure(2, 6)
    estimate = int(round(v.estimate_s * calibration.rate_hz))
    for w in range(v.windows):
        t = v.time_s[w]
        gap.plot(t, v.measured_gap_mm[w], color="0.6", lw=0.8, label="measured" if w == 0 else None)
        gap.plot(
            t[estimate:],
            v.predicted_gap_mm[w, estimate:],
            color="C0",
            lw=1.0,
            label="predicted (calibrated)" if w == 0 else None,
        )
        current.plot(t, v.measured_current_A[w], color="0.6", lw=0.8)
        current.plot(t[estimate:], v.predicted_current_A[w, estimate:], color="C1", lw=1.0)
    gap.set_ylabel("measured gap x_meas [mm]")
    gap.invert_yaxis()
    gap.legend(loc="best", fontsize=8)
    gap.set_title(
        f"Held-out prediction: state from {v.estimate_s * 1e3:g} ms, then {v.horizon_s * 1e3:g} ms ahead "
        f"(NRMSE gap {v.nrmse_gap:.3f}, current {v.nrmse_current:.3f})"
    )
    current.set_ylabel("coil current I [A]")
    current.set_xlabel("time t [s]")
    for ax in (gap, current):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    return figure


def delay_figure(calibration: Calibration):
    """RMS residual of the current loop's law [V] against the delay tried [ms]."""
    d, rate = calibration.delay, calibration.rate_hz
    if d is None:
        raise ValueError("delay_figure: the calibration fitted no delay")
    figure, (ax,) = _figure(1, 3.5)
    delays_ms = np.arange(len(d.rms_by_delay_V)) * 1e3 / rate
    ax.semilogy(delays_ms, d.rms_by_delay_V, "o-", ms=3)
    ax.semilogy([d.delay_ms], [d.rms_V], "o", color="C3", label=f"fitted: {d.delay_ms:g} ms")
    ax.set_xlabel("transport delay on the current command [ms]")
    ax.set_ylabel("RMS residual of ΔV [V]")
    ax.set_title("The PI current loop's law against the delay tried")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    figure.tight_layout()
    return figure
