"""Calibration (issue #14): the twin's constants recovered from recordings, the recording's checks.

Thresholds are the issue's: twin-made recordings within 1 % (the offset within 0.02 mm), a
recording of the independent solve_ivp plant within 2 %; the delay is a whole number of
samples and must be found exactly.  The plant's ladder (issue #36): the ideal law stands on
recordings of an ideal plant, and on the four rigs beyond it it is never reported fitting with
a biased sensor.

Each recording is fitted once per session (``twin_runs``, ``independent_run``: session
fixtures shared by the tests that read them); the statistical checks are ``slow``.
"""

from __future__ import annotations

import json
import math
import tomllib
import warnings

import numpy as np
import pytest
import scipy.io

from maglev import calibrate as cal
from maglev import twin
from maglev.calibrate import constants as cal_constants
from maglev.calibrate import fit as cal_fit
from maglev.calibrate import ladder as cal_ladder
from maglev.calibrate import report as cal_report
from maglev.calibrate import verdict as cal_verdict
from maglev.outputs import write_csv_atomic
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.twin.quantities import quantity
from tests.support.independent import K_READOUT, KM, RS, L, R, Rig
from tests.support.recordings import twin_recording
from tests.support.rigs import QUANSER, as_recording, can_lift_off, random_levitating_truth, record_rig

#: issue #14: "each fitted constant within 1 % of the truth (offset within 0.02 mm)"
TWIN_REL_TOL = 0.01
OFFSET_TOL_MM = 0.02
#: issue #14: "a recording the twin did not make ... recovered within 2 %"
INDEPENDENT_REL_TOL = 0.02

DURATION_S = 6.0

# K_m ±10 %, R ±20 %, L ±20 %, sensor gain ±5 %, offset ±0.5 mm: each sign in some case.  A coil
# 20 % hotter cannot lift the ball off the post at 24 V (24 V/(12 + 1) Ω = 1.85 A, lift-off needs
# 1.9 A even with K_m +10 %), so that recording starts levitating, as it would on the rig.
TWIN_CASES = {
    "piv-from-post": dict(
        controller="piv",
        initial="post",
        km_scale=1.1,
        resistance_scale=0.8,
        inductance_scale=1.2,
        sensor_gain_scale=1.05,
        sensor_offset_mm=0.5,
        delay_samples=2,
        stop_s=0.5,
        seed=1,
    ),
    "piv-hot-coil-levitating": dict(
        controller="piv",
        initial="levitating",
        km_scale=1.1,
        resistance_scale=1.2,
        inductance_scale=0.8,
        sensor_gain_scale=0.95,
        sensor_offset_mm=-0.5,
        delay_samples=0,
        stop_s=0.5,
        seed=2,
    ),
    "eimc-from-post": dict(
        controller="eimc",
        initial="post",
        km_scale=0.9,
        resistance_scale=0.8,
        inductance_scale=0.8,
        sensor_gain_scale=1.05,
        sensor_offset_mm=-0.5,
        delay_samples=1,
        seed=3,
    ),
}


def _assert_recovered(values: dict, truth: dict, names, rel_tol: float) -> None:
    for name in names:
        if name == "sensor_offset_mm":
            assert abs(values[name] - truth[name]) <= OFFSET_TOL_MM, (name, values[name], truth[name])
        elif name == "delay_ms":
            assert values[name] == pytest.approx(truth[name], abs=1e-9), (name, values[name], truth[name])
        else:
            assert values[name] == pytest.approx(truth[name], rel=rel_tol), (name, values[name], truth[name])


def _truth_constants(truth: dict) -> cal_constants.Constants:
    """The constants a recording was made with (the ladder's terms off unless given)."""
    names = cal.PLANT_NAMES + cal.SENSOR_NAMES
    return cal.nominal_constants().replace(**{k: truth[k] for k in names if k in truth})


@pytest.fixture(scope="session")
def twin_runs(tmp_path_factory):
    """Each case: its recording (written as a rig's CSV, read back) and its calibration."""
    out = {}
    folder = tmp_path_factory.mktemp("recordings")
    for name, settings in TWIN_CASES.items():
        made = twin_recording(DURATION_S, **settings)
        recording = cal.load_recording(made.write_csv(folder / f"{name}.csv"))
        out[name] = (made, recording, cal.calibrate(recording, progress=False))
    return out


@pytest.mark.parametrize("case", list(TWIN_CASES))
def test_twin_recording_recovers_every_constant(twin_runs, case):
    made, _, calibration = twin_runs[case]
    assert calibration.fitted == cal.DEFAULT_FIT
    _assert_recovered(calibration.values, made.truth, cal.DEFAULT_FIT, TWIN_REL_TOL)
    assert calibration.values["mass_kg"] == made.truth["mass_kg"]  # held, as the default says


@pytest.mark.parametrize("case", list(TWIN_CASES))
def test_confidence_intervals_cover_the_truth(twin_runs, case):
    """The 95 % half-widths are honest: no truth beyond three of them (six standard deviations)."""
    made, _, calibration = twin_runs[case]
    for name in calibration.fitted_constants:
        assert abs(calibration.values[name] - made.truth[name]) <= 3 * calibration.ci95[name], name
    correlation = calibration.correlation
    assert np.allclose(np.diag(correlation), 1.0) and np.allclose(correlation, correlation.T)
    assert np.all(np.abs(correlation) <= 1 + 1e-9)


def test_calibrated_twin_predicts_the_held_out_segment_as_well_as_the_truth(twin_runs):
    """Held out: the calibrated constants predict as the true ones do (the state estimated from
    20 ms of noisy data limits both), and far better than the nominal model."""
    for case, (made, recording, calibration) in twin_runs.items():
        v = calibration.validation
        assert v.windows > 0 and v.horizon_s > 0
        truth = _truth_constants(made.truth)
        best = cal.predict_held_out(
            recording,
            truth,
            round(v.start_s * recording.rate_hz),
            round(calibration.window_s * recording.rate_hz),
            round(v.estimate_s * recording.rate_hz),
            (calibration.sigma_gap_m, calibration.sigma_current_A),
            stop=round(v.end_s * recording.rate_hz),
        )
        assert v.nrmse_gap <= 1.05 * best.nrmse_gap, case
        assert v.nrmse_current <= 1.05 * best.nrmse_current, case
        assert v.nominal_nrmse_gap > 3 * v.nrmse_gap and v.nominal_nrmse_current > 3 * v.nrmse_current, case


def test_without_the_ball_on_the_post_the_report_says_so_and_the_intervals_widen_honestly():
    """No resting samples: gain, offset and K_m are then nearly confounded; the calibration says
    so, and its intervals still cover the truth (they are wide, not wrong)."""
    settings = dict(TWIN_CASES["piv-hot-coil-levitating"], stop_s=0.0)
    made = twin_recording(DURATION_S, **settings)
    recording = _in_memory(made)
    calibration = cal.calibrate(recording, progress=False)
    assert calibration.resting_samples == 0
    assert any("resting on the post" in note for note in calibration.notes)
    # it never touches the post: every window is airborne, classified against the post, not the top
    assert np.max(made.true_gap_m) < twin.PlantParams.from_model(twin.load_model()).travel_m - 1e-3
    assert calibration.airborne_windows == calibration.windows
    for name in calibration.fitted_constants:
        assert abs(calibration.values[name] - made.truth[name]) <= 3 * calibration.ci95[name], name
    names = calibration.fitted_constants
    gain, offset, km = (names.index(n) for n in ("sensor_gain_mm_per_V", "sensor_offset_mm", "km"))
    assert abs(calibration.correlation[km, gain]) > 0.95 and abs(calibration.correlation[km, offset]) > 0.95


def test_a_note_that_no_longer_applies_is_not_shown():
    """Without the ball on the post, holding the offset answers the note: it is not shown."""
    settings = dict(TWIN_CASES["piv-hot-coil-levitating"], stop_s=0.0, sensor_offset_mm=0.0)
    recording = _in_memory(twin_recording(4.0, **settings))
    calibration = cal.calibrate(
        recording, fixed={"sensor_offset_mm": 0.0}, fit=("km", "sensor_gain_mm_per_V"), progress=False, max_windows=20
    )  # a note's logic: 20 windows of the 53 are enough (the model, R and L held wrong, fits slowly)
    assert not any("resting on the post" in note for note in calibration.notes)
    assert "resting on the post" not in calibration.summary_text()


def test_the_held_out_span_is_held_out_whole(twin_runs):
    """Every sample of the held-out span is predicted and scored and none is fitted; a run put
    down at the end keeps its final rest in the fit (it pins the offset), before which the span
    ends.  A span with the ball on the post scores the resting windows too."""
    made, recording, calibration = twin_runs["piv-from-post"]
    v = calibration.validation
    rate = recording.rate_hz
    first, stop = round(v.start_s * rate), round(v.end_s * rate)
    scored = set(np.round(v.time_s.ravel() * rate).astype(int).tolist())
    assert set(range(first, stop)) <= scored
    assert calibration.residual_time_s.max() < calibration.fit_end_s <= v.start_s
    travel = twin.PlantParams.from_model(twin.load_model()).travel_m
    assert np.all(made.true_gap_m[stop:] >= travel - 1e-5)  # after the span: resting only
    assert any("rests on the post from" in note for note in calibration.notes)
    # scored over the put-down itself: the resting windows are in the score
    truth = _truth_constants(made.truth)
    window = round(calibration.window_s * rate)
    held = cal.predict_held_out(
        recording, truth, first, window, round(v.estimate_s * rate), (calibration.sigma_gap_m, 2e-3)
    )
    assert not held.windows.airborne.all() and held.windows.start[-1] + window == len(recording)
    assert np.isfinite(held.nrmse_gap)


def test_a_plant_fit_through_a_miscalibrated_sensor_says_it_does_not_fit():
    """Issue #25: K_m +11 % with an interval of ±0.28 % and no warning.  The sensor held at
    Quanser's (gain 1.03, offset +0.2 mm in truth): the residual is far above the noise floor,
    and the verdict says the intervals are not to be trusted."""
    made = twin_recording(DURATION_S, sensor_gain_scale=1.03, sensor_offset_mm=0.2, seed=21)
    fit = ("km", "coil_resistance_ohm", "inductance_H")
    calibration = cal.calibrate(_in_memory(made), fit=fit, progress=False, max_windows=30)  # 30 of 80 show it
    assert not calibration.verdict.fits
    assert calibration.verdict.gap_ratio > cal_verdict.LACK_OF_FIT_RATIO
    assert "does NOT fit" in calibration.summary_text() and "not to be trusted" in calibration.summary_text()


def test_a_drifting_offset_is_found_and_warned():
    """Issue #25: a slow drift of the sensor's offset left K_m and the gain outside their
    intervals with no word.  The score test finds the drift, within a third of its true rate."""
    rate_mm_s = 0.005
    made = twin_recording(DURATION_S, **TWIN_CASES["piv-from-post"] | dict(sensor_offset_drift_mm_per_s=rate_mm_s))
    recording = _in_memory(made)
    calibration = cal.calibrate(recording, progress=False)
    assert any(note.startswith("Drift:") for note in calibration.notes)
    assert calibration.verdict.drift_mm == pytest.approx(rate_mm_s * calibration.fit_end_s, rel=1 / 3)


@pytest.mark.slow
def test_a_drift_fitted_is_recovered_and_every_interval_holds_the_truth():
    """Fitted, the drift is recovered and every interval holds the truth (the offset's at t̄)."""
    rate_mm_s = 0.005
    made = twin_recording(DURATION_S, **TWIN_CASES["piv-from-post"] | dict(sensor_offset_drift_mm_per_s=rate_mm_s))
    recording = _in_memory(made)
    drift = cal_fit.DRIFT_NAME
    fitted = cal.calibrate(recording, fit=(*cal.DEFAULT_FIT, drift), progress=False)
    truth = made.truth | {drift: rate_mm_s}
    truth["sensor_offset_mm"] += rate_mm_s * fitted.drift_origin_s
    for name in fitted.fitted_constants:
        assert abs(fitted.values[name] - truth[name]) <= fitted.ci95[name], (name, fitted.values[name], truth[name])
    assert not any(note.startswith("Drift:") for note in fitted.notes)
    assert drift in fitted.summary_text()


#: Repeated recordings: the same constants, independent noise (issue #25: "at least 90 %").
COVERAGE_RECORDINGS = 20
COVERAGE_AT_LEAST = 0.9


@pytest.mark.slow
def test_intervals_cover_the_truth_in_repeated_recordings():
    """20 recordings of the twin (3 s each) with independent sensor noise: every fitted
    constant's 95 % interval holds the truth in at least 90 % of them."""
    covered: dict[str, int] = {}
    settings = dict(TWIN_CASES["piv-from-post"], stop_s=0.0)
    for k in range(COVERAGE_RECORDINGS):
        made = twin_recording(3.0, **settings | dict(seed=100 + k))
        calibration = cal.calibrate(_in_memory(made), progress=False)
        for name in calibration.fitted_constants:
            inside = abs(calibration.values[name] - made.truth[name]) <= calibration.ci95[name]
            covered[name] = covered.get(name, 0) + int(inside)
    for name, count in covered.items():
        assert count >= COVERAGE_AT_LEAST * COVERAGE_RECORDINGS, (name, count, covered)


def test_km_and_mass_enter_only_as_their_ratio(twin_runs):
    """From motion alone only K_m/M is identifiable: with both free, corr(K_m, M) = +1."""
    made, recording, calibration = twin_runs["piv-from-post"]
    assert calibration.confound["correlation"] > 0.9999
    # the direction the data cannot see: equal relative changes of K_m and M
    direction = (calibration.confound["weakest_direction_ln_km"], calibration.confound["weakest_direction_ln_mass"])
    assert direction == pytest.approx((2**-0.5, 2**-0.5), abs=1e-3)
    assert calibration.confound["ratio_km_per_kg"] == pytest.approx(
        made.truth["km"] / made.truth["mass_kg"], rel=TWIN_REL_TOL
    )
    with pytest.raises(ValueError, match="km and mass_kg"):
        cal.calibrate(recording, fit=("km", "mass_kg"), progress=False)


@pytest.mark.slow
def test_mass_is_recovered_when_km_is_held():
    """The other way round: K_m known (fixed at the model's), the ball's mass fitted."""
    made = twin_recording(DURATION_S, mass_kg=0.0748, resistance_scale=0.9, sensor_offset_mm=0.2, seed=5)
    recording = _in_memory(made)
    calibration = cal.calibrate(
        recording,
        fit=("mass_kg", "coil_resistance_ohm", "inductance_H", "sensor_gain_mm_per_V", "sensor_offset_mm"),
        progress=False,
    )
    _assert_recovered(calibration.values, made.truth, calibration.fitted, TWIN_REL_TOL)
    assert calibration.confound["pair"] == "mass_kg, km"


def _in_memory(made) -> cal.Recording:
    """A twin recording as a Recording without a file (the file path is tested elsewhere)."""
    c = made.columns
    return cal.Recording(
        time_s=c["time_s"],
        gap_meas_m=c["gap_meas_mm"] * 1e-3,
        current_A=c["current_A"],
        voltage_V=c["voltage_V"],
        rate_hz=1000.0,
        ref_m=c["ref_mm"] * 1e-3,
        current_cmd_A=c["current_cmd_A"],
        source="in-memory",
    )


#: The independent rig's truth: K_m −7 %, R_c −15 %, L_c +12 %, gain +3 %, offset +0.3 mm, 1 ms.
INDEPENDENT_TRUTH = {
    "km": KM * 0.93,
    "coil_resistance_ohm": (R - RS) * 0.85,
    "inductance_H": L * 1.12,
    "sensor_gain_mm_per_V": K_READOUT * 1e3 * 1.03,
    "sensor_offset_mm": 0.3,
    "delay_ms": 1.0,
}


@pytest.fixture(scope="session")
def independent_run(tmp_path_factory):
    """A rig the twin did not make (no MuJoCo, a hard-stop post, its own sensor and ADC), logged
    to a CSV and read back; and its calibration."""
    log = record_rig(INDEPENDENT_TRUTH, DURATION_S)
    path = tmp_path_factory.mktemp("rig") / "rig.csv"
    write_csv_atomic(
        path,
        {
            "time_s": log["time_s"],
            "ref_mm": log["ref_m"] * 1e3,
            "gap_meas_mm": log["gap_meas_m"] * 1e3,
            "current_A": log["current_meas_A"],
            "current_cmd_A": log["current_cmd_A"],
            "voltage_V": log["voltage_V"],
        },
        fmt="%.10g",
    )
    return cal.calibrate(cal.load_recording(path), progress=False)


def test_independent_solve_ivp_recording_is_recovered_within_2_percent(independent_run):
    _assert_recovered(independent_run.values, INDEPENDENT_TRUTH, cal.DEFAULT_FIT, INDEPENDENT_REL_TOL)


def test_on_an_ideal_rig_the_ideal_law_stands_without_a_note_of_drift(independent_run, twin_runs):
    """Issue #36: an ideal plant's recording climbs no rung and warns of no drift; on the rig's
    hard-stop post the offset is no longer biased beyond its interval (it was by the twin's 2 µm sink)."""
    for calibration in (independent_run, *(run[2] for run in twin_runs.values())):
        assert calibration.ladder is not None and not calibration.ladder.needs_term, calibration.ladder
        assert calibration.fitted == cal.DEFAULT_FIT and calibration.verdict.fits
        assert not any(note.startswith("Drift:") for note in calibration.notes)
    error = independent_run.values["sensor_offset_mm"] - INDEPENDENT_TRUTH["sensor_offset_mm"]
    assert abs(error) <= independent_run.ci95["sensor_offset_mm"]


def test_the_rung_decision():
    """ΔBIC = ln N_eff − LR below −10 calls a rung; a rival within 10 of the best makes it ambiguous;
    a rung that predicts the held-out span worse than the ideal law is refused."""
    price = 9.0

    def rung(name, ratio, holdout=0.10):
        return cal_ladder.Rung(name, 0.1, ratio**0.5, ratio, 0.1, holdout)

    assert cal_ladder.choose([rung("force_exponent", 18.0)], price, 0.10) == (None, ())  # ΔBIC −9
    assert cal_ladder.choose([rung("force_exponent", 20.0)], price, 0.10) == ("force_exponent", ())
    rungs = [rung("force_exponent", 120.0), rung("km_saturation_per_A2", 111.0), rung("inductance_gap_H", 60.0)]
    assert cal_ladder.choose(rungs, price, 0.10) == (None, ("force_exponent", "km_saturation_per_A2"))
    rungs[1] = rung("km_saturation_per_A2", 109.0)
    assert cal_ladder.choose(rungs, price, 0.10) == ("force_exponent", ())
    assert cal_ladder.choose([rung("force_exponent", 120.0, holdout=0.11)], price, 0.10) == (None, ())


#: Issue #36's four rigs beyond the ideal law (each silently "fitted" before, its error absorbed
#: into the sensor): the term, in calibration's name and unit, and the independent rig.
BEYOND_IDEAL = {
    "force ∝ x^-2.2": ("force_exponent", 2.2, Rig(exponent=2.2)),
    "force ∝ 1/(x + 0.3 mm)²": ("force_gap_offset_mm", 0.3, Rig(gap_offset_m=3e-4)),
    "K_m 10 % saturated at 2 A": ("km_saturation_per_A2", 1 / 36, Rig(saturation_per_A2=1 / 36)),
    "a quadratic sensor": ("sensor_quadratic_per_mm", 0.004, Rig(sensor_quadratic_per_m=4.0)),
}


@pytest.mark.slow
@pytest.mark.parametrize("plant", list(BEYOND_IDEAL))
def test_the_ideal_law_never_fits_a_rig_beyond_it_with_a_biased_sensor(plant, tmp_path):
    """Issue #36: either the right rung is chosen and every interval (its term's too) holds the
    truth; or the verdict says the model does not fit and names the term among the likely ones;
    or, for a term no recording of this kind can identify (a gap offset: the ball under
    F ∝ 1/(x + x₀)² flies as an ideal ball at x + x₀ would), a note names it with what it does to
    the sensor's gain, that shift is the bias the gain shows, and every interval, widened by what
    the term moves, holds the truth: the gain is reported uncertain, not biased."""
    term, value, rig = BEYOND_IDEAL[plant]
    calibration = cal.calibrate(as_recording(record_rig(QUANSER, DURATION_S, rig=rig, seed=12)), progress=False)
    ladder = calibration.ladder
    truth = QUANSER | {term: value}
    if ladder.chosen is not None:
        assert ladder.chosen == term, ladder
        for name in calibration.fitted_constants:
            assert abs(calibration.values[name] - truth[name]) <= calibration.ci95[name], name
        assert term in calibration.verdict.text and calibration.verdict.fits
        # calibrated.toml carries the rung, and a run on it is that rung
        cal.write_calibration(calibration, tmp_path / "out")
        values = tomllib.loads((tmp_path / "out" / "calibrated.toml").read_text())
        assert values[term] == calibration.values[term]
        config = RunConfig().with_overrides(values)
        assert getattr(config, term) == values[term]
        if quantity(term).in_model:  # written into the twin's plugin
            assert quantity(term).read(twin.load_model(**config.plant_overrides())) == pytest.approx(values[term])
    elif ladder.ambiguous:
        assert term in ladder.ambiguous and not calibration.verdict.fits
        assert "does NOT fit" in calibration.verdict.text and cal_ladder.WORDS[term] in calibration.verdict.text
    else:
        assert term in ladder.unidentified, ladder
        note = next(n for n in calibration.notes if cal_ladder.WORDS[term] in n)
        assert "sensor_gain_mm_per_V" in note
        shift = ladder.unidentified[term]["moves"]["sensor_gain_mm_per_V"] * value / cal_ladder.PLAUSIBLE[term]
        bias = math.log(calibration.values["sensor_gain_mm_per_V"] / truth["sensor_gain_mm_per_V"])
        assert bias == pytest.approx(-shift, rel=0.3), (bias, shift)
        for name in calibration.fitted_constants:
            assert abs(calibration.values[name] - truth[name]) <= calibration.ci95[name], name


#: Issue #36's random rigs in the slow suite: a few short ones (the benchmark runs 20 of 5–15 s).
RIGS, RIGS_DURATION_S, RIGS_AT_LEAST = 5, 5.0, 4


@pytest.mark.slow
def test_intervals_hold_on_recordings_of_rigs_with_random_constants():
    """Rigs we did not make, with issue #36's random constants (K_m ×0.7–2.0, R_c 6–16 Ω, …, 1 kHz
    or 500 Hz): each reported constant's interval holds the truth in all but at most one, all but
    at most one judged to fit, and none warns of a drift it does not have."""
    rng = np.random.default_rng(3600)
    held: dict[str, list[bool]] = {}
    fits, drifts = 0, 0
    for k in range(RIGS):
        truth, rate, _ = random_levitating_truth(rng)
        start = "post" if can_lift_off(truth) else "levitating"
        log = record_rig(truth, RIGS_DURATION_S, seed=4000 + k, rate_hz=rate, start=start, stop_s=0.5)
        calibration = cal.calibrate(as_recording(log, rate), progress=False)
        fits += calibration.verdict.fits
        drifts += any(note.startswith("Drift:") for note in calibration.notes)
        for name in calibration.fitted:
            value, error = calibration.values[name], calibration.values[name] - truth[name]
            inside = value == truth[name] if name == "delay_ms" else abs(error) <= calibration.ci95[name]
            held.setdefault(name, []).append(bool(inside))
    assert drifts == 0 and fits >= RIGS_AT_LEAST
    for name, inside in held.items():
        assert sum(inside) >= len(inside) - (RIGS - RIGS_AT_LEAST), (name, inside)


# ---- the twin in a batch is the twin ------------------------------------------------------------


def test_batched_windows_step_exactly_as_the_plant_does(twin_runs):
    """TwinBatch (mujoco.rollout) against Plant.step, for the nominal and a perturbed model in turn:
    each model must run on data of its own (the plugin caches its constants in mjData)."""
    _, recording, _ = twin_runs["piv-from-post"]
    windows = cal.Windows(np.array([1500, 3000]), 40, np.array([True, True]))
    perturbed = {"km": 7.1e-5, "coil_resistance_ohm": 8.5, "inductance_H": 0.45, "mass_kg": 0.068}
    nominal = twin.PlantParams.from_model(twin.load_model())
    nominal_plant = {k: getattr(nominal, k) for k in perturbed}
    with cal.TwinBatch(recording, windows, nthread=2) as batch:
        for constants in (nominal_plant, perturbed, nominal_plant):
            start = (np.array([0.0091, 0.0088]), np.array([0.01, -0.02]), np.array([1.2, 1.1]))
            gap, current = batch.run(constants, *start)
            for w, k0 in enumerate(windows.start):
                plant = twin.Plant(model=twin.load_model(**constants), sensor=twin.SensorParams(ideal=True))
                plant.data.qpos[plant.gap_index], plant.data.qvel[plant.velocity_index] = start[0][w], start[1][w]
                plant.data.act[plant.current_index] = start[2][w]
                gaps, currents = [plant.gap_m], [plant.current_A]
                for k in range(k0, k0 + windows.length - 1):
                    plant.step(recording.voltage_V[k])
                    gaps.append(plant.gap_m), currents.append(plant.current_A)
                np.testing.assert_allclose(gap[w], gaps, rtol=0, atol=1e-12)
                np.testing.assert_allclose(current[w], currents, rtol=0, atol=1e-12)


# ---- outputs ------------------------------------------------------------------------------------


def test_outputs_round_trip(twin_runs, tmp_path):
    made, _, calibration = twin_runs["piv-from-post"]
    written = cal.write_calibration(calibration, tmp_path / "out")
    assert sorted(p.name for p in written) == sorted(cal.OUTPUT_FILES)
    with open(tmp_path / "out" / "calibrated.toml", "rb") as f:
        toml = tomllib.load(f)
    assert set(toml) == set(cal.DEFAULT_FIT)  # the fitted keys only; mass_kg is held at the model's
    for name in cal.DEFAULT_FIT:
        assert toml[name] == calibration.values[name]
    text = (tmp_path / "out" / "calibrated.toml").read_text()
    assert text.startswith("# ") and "# mass_kg = 0.068 kg not written" in text
    summary = json.loads((tmp_path / "out" / "calibration.json").read_text())
    assert summary["values"] == pytest.approx(calibration.values)
    report = (tmp_path / "out" / "results.md").read_text()
    for name in cal.QUANTITIES:
        assert f"`{name}`" in report
    # the terminal shows what results.md says: the verdict and every note, the same text
    terminal = calibration.summary_text()
    assert calibration.verdict.text.startswith("The model fits")
    for line in calibration.verdict_lines():
        assert f"- {line}" in report and f"- {line}" in terminal
    for name in calibration.fitted_constants:
        assert f"{calibration.ci95[name]:.3g}" in terminal
    for figure in ("residuals.png", "validation.png", "delay.png"):
        assert (tmp_path / "out" / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_held_value_given_by_the_user_is_written_with_the_fit(twin_runs, tmp_path):
    """A weighed ball: K_m is fitted with that mass, so the calibrated run needs it too."""
    made, recording, _ = twin_runs["eimc-from-post"]
    fit = tuple(n for n in cal.DEFAULT_FIT if n != "delay_ms")
    calibration = cal.calibrate(recording, fit=fit, fixed={"mass_kg": 0.0712}, progress=False, max_windows=30)
    # a ball said to be 4.7 % heavier: K_m comes out 4.7 % larger, K_m/M as before
    ratio = made.truth["km"] / made.truth["mass_kg"]
    assert calibration.values["km"] / 0.0712 == pytest.approx(ratio, rel=TWIN_REL_TOL)
    cal.write_calibration(calibration, tmp_path / "out")
    with open(tmp_path / "out" / "calibrated.toml", "rb") as f:
        toml = tomllib.load(f)
    assert toml == {name: calibration.values[name] for name in fit} | {"mass_kg": 0.0712}


def test_nothing_is_written_when_writing_fails(twin_runs, tmp_path, monkeypatch):
    _, _, calibration = twin_runs["piv-from-post"]

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(cal_report, "save_figure_atomic", broken)
    with pytest.raises(OSError, match="disk full"):
        cal.write_calibration(calibration, tmp_path / "out")
    with pytest.raises(OSError, match="disk full"):
        cal.write_calibration(calibration, tmp_path / "new" / "deeper" / "out")
    assert list(tmp_path.iterdir()) == []


# ---- reading recordings -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def columns():
    """A short, good recording's columns (CSV names and units)."""
    return twin_recording(3.0, seed=9).columns


def _write(path, columns, **changes):
    out = dict(columns)
    for name, value in changes.items():
        if value is None:
            out.pop(name)
        else:
            out[name] = value
    write_csv_atomic(path, out, fmt="%.10g")
    return path


def _nan_at(values, k):
    values = values.copy()
    values[k] = np.nan
    return values


def _repeat_at(values, k):
    values = values.copy()
    values[k] = values[k - 1]
    return values


BAD_RECORDINGS = {
    "missing current": (dict(current_A=None), {}, ["'current_A'", "current_A"]),
    "missing gap": (dict(gap_meas_mm=None), {}, ["gap_meas_mm", "sensor_V"]),
    "time does not increase": (
        dict(time_s=lambda c: _repeat_at(c["time_s"], 100)),
        {},
        ["time_s", "line 102", "must increase"],
    ),
    "NaN": (dict(voltage_V=lambda c: _nan_at(c["voltage_V"], 57)), {}, ["voltage_V", "line 59", "nan"]),
    "wrong rate": ({}, dict(expected_rate_hz=500.0), ["1000 Hz", "500 Hz"]),
    "not uniform": (
        dict(time_s=lambda c: c["time_s"] + np.where(np.arange(c["time_s"].size) >= 200, 4e-4, 0)),
        {},
        ["line 202", "uniformly"],
    ),
    "not a twin rate": (dict(time_s=lambda c: c["time_s"] * 1.5), {}, ["667 Hz", "whole number"]),
    "too short": (
        {
            k: (lambda name: lambda c: c[name][:1500])(k)
            for k in ("time_s", "ref_mm", "gap_meas_mm", "current_A", "current_cmd_A", "voltage_V")
        },
        {},
        ["1.5 s", "at least 2 s"],
    ),
    "map names an unknown column": ({}, dict(column_map={"gap_mm": "gap_meas_mm"}), ["'gap_mm'", "allowed"]),
    "map names a missing file column": ({}, dict(column_map={"current_A": "I"}), ["column_map['current_A']", "'I'"]),
    "map gives a CSV column a number": ({}, dict(column_map={"current_A": 3}), ["column_map['current_A']", "name"]),
    "map sends two names to one column": (
        {},
        dict(column_map={"current_A": "voltage_V", "voltage_V": "voltage_V"}),
        ["voltage_V", "same file column"],
    ),
}


#: The column maps that cannot be honoured (of a wrong shape, or naming what the file lacks): the
#: option's error (a FieldError of ``column_map``, the front ends' ``columns``), not the recording's.
BAD_MAPS = {
    "map names an unknown column",
    "map sends two names to one column",
    "map names a missing file column",
    "map gives a CSV column a number",
}


@pytest.mark.parametrize("case", list(BAD_RECORDINGS))
def test_bad_recordings_are_refused_naming_the_problem_and_nothing_is_written(case, columns, tmp_path):
    from maglev.request import FieldError

    changes, options, expected = BAD_RECORDINGS[case]
    changes = {k: (v(columns) if callable(v) else v) for k, v in changes.items()}
    path = _write(tmp_path / "rec.csv", columns, **changes)
    refusal = FieldError if case in BAD_MAPS else cal.RecordingError
    with pytest.raises(refusal) as error:
        cal.load_recording(path, options.get("column_map"), options.get("expected_rate_hz"))
    for text in expected:
        assert text in str(error.value), (text, str(error.value))
    with pytest.raises(refusal):
        cal.calibrate_command(
            path,
            tmp_path / "out",
            column_map=options.get("column_map"),
            rate_hz=options.get("expected_rate_hz"),
            progress=False,
        )
    assert not (tmp_path / "out").exists()


def test_a_ball_that_never_lifts_off_is_refused(columns, tmp_path):
    on_post = np.full(columns["time_s"].size, 14.0)
    path = _write(tmp_path / "rec.csv", columns, gap_meas_mm=on_post)
    with pytest.raises(cal.RecordingError, match=r"gap_meas_mm\) holds 14 mm throughout: no motion"):
        cal.calibrate_command(path, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


# ---- units and plausibility, before any fit (issue #25) ------------------------------------------

#: A column in the wrong unit: the change to the good recording, and what the one line must say.
WRONG_UNITS = {
    "mm under the metres column": (
        lambda c: dict(gap_meas_mm=None, gap_meas_m=c["gap_meas_mm"]),
        ["gap_meas_m", "millimetres under a metre column?", "--column gap_meas_m=gap_meas_m*0.001"],
    ),
    "metres under the mm column": (
        lambda c: dict(gap_meas_mm=c["gap_meas_mm"] * 1e-3),
        ["gap_meas_mm", "holds 0.00", "metres under a millimetre column?", "gap_meas_mm=gap_meas_mm*1000"],
    ),
    "current in mA": (
        lambda c: dict(current_A=c["current_A"] * 1e3),
        ["current_A", "milliamperes under an ampere column?", "current_A=current_A*0.001"],
    ),
    "time in ms": (
        lambda c: dict(time_s=c["time_s"] * 1e3),
        ["time_s steps by 1 s", "milliseconds under a second column?", "time_s=time_s*0.001"],
    ),
    "voltage in mV": (
        lambda c: dict(voltage_V=c["voltage_V"] * 1e3),
        ["voltage_V", "rail", "millivolts under a volt column?"],
    ),
}


@pytest.mark.parametrize("case", list(WRONG_UNITS))
def test_a_column_in_the_wrong_unit_is_named_with_the_likely_mistake(case, columns, tmp_path):
    """Each limit is the plant's (travel, ADC reach, the coil's 0–3 A, the rail, the unstable
    time constant): the one line names the column, what it holds and the unit it looks like."""
    change, expected = WRONG_UNITS[case]
    path = _write(tmp_path / "rec.csv", columns, **change(columns))
    with pytest.raises(cal.RecordingError) as error:
        cal.load_recording(path)
    message = str(error.value)
    assert "\n" not in message
    for text in expected:
        assert text in message, (text, message)


def test_the_unit_can_be_stated_instead_of_rewriting_the_file(columns, tmp_path):
    good = cal.load_recording(_write(tmp_path / "good.csv", columns))
    path = _write(
        tmp_path / "rec.csv",
        columns,
        current_A=None,
        I_mA=columns["current_A"] * 1e3,
        time_s=columns["time_s"] * 1e3,
    )
    stated = cal.load_recording(path, {"current_A": "I_mA*0.001", "time_s": "time_s*1e-3"})
    np.testing.assert_allclose(stated.current_A, good.current_A, rtol=1e-9)
    assert stated.rate_hz == good.rate_hz
    assert "current_A ← I_mA" in stated.columns and "current_A" in good.columns  # what was read, and from where


def test_a_value_that_is_no_number_is_named_as_the_file_has_it_and_a_header_alone_has_no_samples(columns, tmp_path):
    """One line naming the column, the line and the value as a number (not numpy's repr); a
    header without rows: no samples, no warning from the reader."""
    gap = columns["gap_meas_mm"].copy()
    gap[3] = np.nan
    with pytest.raises(cal.RecordingError, match=r"column 'gap_meas_mm' \(gap_meas_mm\), line 5: nan; every value"):
        cal.load_recording(_write(tmp_path / "nan.csv", columns, gap_meas_mm=gap))
    (tmp_path / "empty.csv").write_text(",".join(columns) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # loadtxt's "input contained no data" would be one
        with pytest.raises(cal.RecordingError, match="0 sample"):
            cal.load_recording(tmp_path / "empty.csv")


def test_a_twin_trace_is_read_by_its_measured_current_and_says_so(columns, tmp_path):
    """A trace logs the true current and the ADC's reading of it: the reading is what a rig
    records, so it is read, and the columns read say which (results.md prints them)."""
    true = columns["current_A"] * 1000.0  # a true current no rig could log: were it read, it would be refused
    path = _write(tmp_path / "trace.csv", columns, current_A=true, current_meas_A=columns["current_A"])
    read = cal.load_recording(path)
    np.testing.assert_allclose(read.current_A, columns["current_A"], rtol=1e-9)  # as written, 10 digits
    assert "current_A ← current_meas_A" in read.columns
    with pytest.raises(ConfigError, match=r"column_map\['current_A'\]='I_mA\*milli': 'milli' after '\*' is not"):
        cal.load_recording(path, {"current_A": "I_mA*milli"})


#: Every refusal, as each front end is given it: the command line's arguments (beside the
#: recording) and the Python keywords of the same bad value; the field as the command line and
#: as Python name it (``maglev.request.FieldError``); and what both say of it (another field in it
#: as ``{fit}``, named as each front end names it: ``--fit``, ``fit``).  The request
#: refuses the shapes (a number, a positive rate, a column map), the calibration the rest
#: (what can be fitted or held, at what values), before any fit.
REFUSALS = {
    "km and mass": (
        ["--fit", "km,mass_kg"],
        {"fit": ["km", "mass_kg"]},
        "--fit",
        "fit",
        "km and mass_kg together cannot be identified",
    ),
    "km and mass, the advice": (
        ["--fit", "km,mass_kg"],
        {"fit": ["km", "mass_kg"]},
        "--fit",
        "fit",
        "(the ball weighed: mass_kg in {fixed})",
    ),
    "unknown fit": (["--fit", "km,gain"], {"fit": ["km", "gain"]}, "--fit", "fit", "unknown constant(s) gain;"),
    "a .mat variable of a CSV": (
        ["--mat-variable", "data"],
        {"mat_variable": "data"},
        "--mat-variable 'data'",
        "mat_variable='data'",
        "names a .mat file's matrix; this recording is a CSV",
    ),
    "a user's braces": (["--fit", "km,{x}"], {"fit": ["km", "{x}"]}, "--fit", "fit", "unknown constant(s) {x};"),
    "fix a fitted constant": (
        ["--fix", "km=7e-5"],
        {"fixed": {"km": 7e-5}},
        "--fix km",
        "fixed['km']",
        "km is also in {fit}; a constant is either fitted or held",
    ),
    "fix not a number": (
        ["--fit", "inductance_H", "--fix", "km=abc"],
        {"fit": ["inductance_H"], "fixed": {"km": "abc"}},
        "--fix km='abc'",
        "fixed['km']='abc'",
        "not a number [N·m²/A²]",
    ),
    "fix not finite": (
        ["--fit", "km", "--fix", "inductance_H=nan"],
        {"fit": ["km"], "fixed": {"inductance_H": math.nan}},
        "--fix inductance_H='nan'",
        "fixed['inductance_H']=nan",
        "must be a finite number [H]",
    ),
    "fix beyond the plant": (
        ["--fix", "inductance_H=1e-30", "--fit", "km"],
        {"fixed": {"inductance_H": 1e-30}, "fit": ["km"]},
        "--fix inductance_H=1e-30",
        "fixed['inductance_H']=1e-30",
        "must be within",
    ),
    "fix the delay": (
        ["--fit", "km", "--fix", "delay_ms=2"],
        {"fit": ["km"], "fixed": {"delay_ms": 2}},
        "--fix delay_ms",
        "fixed['delay_ms']",
        "cannot be held",
    ),
    "rate infinite": (
        ["--rate", "inf"],
        {"rate_hz": math.inf},
        "--rate 'inf'",
        "rate_hz=inf",
        "must be a finite number > 0 [Hz]",
    ),
    "rate zero": (["--rate", "0"], {"rate_hz": 0}, "--rate '0'", "rate_hz=0", "must be a finite number > 0 [Hz]"),
    "rate text": (["--rate", "fast"], {"rate_hz": "fast"}, "--rate 'fast'", "rate_hz='fast'", "not a number [Hz]"),
    "column scale": (
        ["--column", "current_A=current_A*x"],
        {"columns": {"current_A": "current_A*x"}},
        "--column current_A='current_A*x'",
        "columns['current_A']='current_A*x'",
        "'x' after '*' is not a number",
    ),
    "column scale zero": (
        ["--column", "current_A=current_A*0"],
        {"columns": {"current_A": "current_A*0"}},
        "--column current_A='current_A*0'",
        "columns['current_A']='current_A*0'",
        "a finite, non-zero scale",
    ),
    "column unknown": (
        ["--column", "gap=gap_meas_mm"],
        {"columns": {"gap": "gap_meas_mm"}},
        "--column gap",
        "columns['gap']",
        "not a recording column; allowed: time_s,",
    ),
    "a column the file lacks": (
        ["--column", "current_A=I"],
        {"columns": {"current_A": "I"}},
        "--column current_A='I'",
        "columns['current_A']='I'",
        "rec.csv has no column 'I'; it has: time_s,",
    ),
    "two columns from one": (
        ["--column", "current_A=voltage_V", "--column", "voltage_V=voltage_V"],
        {"columns": {"current_A": "voltage_V", "voltage_V": "voltage_V"}},
        "--column current_A='voltage_V'",
        "columns['current_A']='voltage_V'",
        "the same file column as voltage_V",
    ),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_both_front_ends_refuse_the_same_value_each_naming_the_field_its_own_way(case, columns, tmp_path, maglev_cli):
    """The command line (one line, exit 2) and ``maglev.calibrate_recording`` (a ConfigError)
    refuse the same bad value with the same words, the field named by its option there
    (``--fix km``) and by its keyword here (``fixed['km']``); nothing written by either."""
    from maglev import ConfigError, calibrate_recording

    arguments, keywords, option, keyword, says = REFUSALS[case]
    on_the_line = says.replace("{fit}", "--fit").replace("{fixed}", "--fix")
    in_python = says.replace("{fit}", "fit").replace("{fixed}", "fixed")
    path = _write(tmp_path / "rec.csv", columns)
    done = maglev_cli.here("calibrate", path, "--quiet", "--out", tmp_path / "cli", *arguments)
    line = done.stderr
    assert done.returncode == 2 and line.count("\n") == 1 and "Traceback" not in line, line
    assert line.startswith(f"maglev calibrate: error: {option}: ") and on_the_line in line, line
    with pytest.raises(ConfigError) as error:
        calibrate_recording(path, out_dir=tmp_path / "api", **keywords)
    message = str(error.value)
    assert message.startswith(f"{keyword}: ") and in_python in message and "--" not in message, message
    for out in ("cli", "api"):
        assert not (tmp_path / out).exists() or not any((tmp_path / out).iterdir())


@pytest.mark.parametrize(
    "keywords, says",
    [
        ({"fit": "km,inductance_H"}, "fit='km,inductance_H': must be a list of constants' names: one goes in a list"),
        ({"fit": 3}, "fit=3: must be a list of constants' names"),
        ({"fixed": {"km": True}}, "fixed['km']=True: must be a finite number [N·m²/A²]"),
        ({"fixed": [("km", 7e-5)]}, "fixed=[('km', 7e-05)]: must be a mapping of constants"),
        ({"columns": {"current_A": 2.5}}, "columns['current_A']=2.5: must be a column name (CSV) or a row number"),
        ({"fixed": {1: 2.0}}, "fixed=1: its keys must be constants' names (text)"),
        ({"columns": ["current_A"]}, "columns=['current_A']: must be a mapping of our columns to the file's"),
        ({"rate_hz": True}, "rate_hz=True: must be a finite number > 0 [Hz]"),
        ({"mat_variable": 3}, "mat_variable=3: must be text"),
        ({"force": "no"}, "force='no': must be true or false"),
        ({"recording": b"rec.csv"}, "recording=b'rec.csv': must be a path"),
    ],
)
def test_the_python_api_refuses_what_the_command_line_cannot_give(keywords, says, tmp_path):
    """What only Python can hand over (text for a list, true/false for a number, a number for a
    column, bytes for a path) is refused by the request, naming the keyword, before the
    recording is read: the file named here does not exist."""
    from maglev import ConfigError, calibrate_recording

    keywords = {"recording": tmp_path / "missing.csv"} | keywords
    with pytest.raises(ConfigError) as error:
        calibrate_recording(out_dir=tmp_path / "out", **keywords)
    assert str(error.value).startswith(says), str(error.value)
    assert not (tmp_path / "out").exists()


def test_a_recording_in_another_encoding_or_with_an_over_long_field_is_refused(columns, tmp_path):
    path = _write(tmp_path / "rec.csv", columns)
    text = path.read_text()
    (tmp_path / "latin.csv").write_bytes(text.replace("time_s", "time_s\xb5", 1).encode("latin-1"))
    with pytest.raises(cal.RecordingError, match="is not UTF-8 text"):
        cal.load_recording(tmp_path / "latin.csv")
    (tmp_path / "utf16.csv").write_text(text, encoding="utf-16")  # with its byte-order mark: read
    assert len(cal.load_recording(tmp_path / "utf16.csv")) == len(columns["time_s"])
    lines = text.splitlines()
    lines[5] = lines[5] + "," + "9" * 200_000
    (tmp_path / "long.csv").write_text("\n".join(lines))
    with pytest.raises(cal.RecordingError, match=r"line 6: not CSV calibrate can read"):
        cal.load_recording(tmp_path / "long.csv")


def test_mujoco_warnings_are_counted_not_logged(tmp_path, monkeypatch):
    """A diverging model warns; the warning is counted and kept, and no MUJOCO_LOG.TXT appears."""
    import mujoco

    from maglev.twin.warnings import captured_warnings

    monkeypatch.chdir(tmp_path)
    model = twin.load_model()
    data = mujoco.MjData(model)
    with captured_warnings() as warnings:
        data.qvel[:] = np.nan
        mujoco.mj_step(model, data)
    assert warnings.count >= 1 and warnings.messages and all(isinstance(m, str) for m in warnings.messages)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_a_non_numeric_cell_is_named(columns, tmp_path):
    path = _write(tmp_path / "rec.csv", columns)
    lines = path.read_text().splitlines()
    cells = lines[10].split(",")
    cells[4] = "n/a"
    lines[10] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(cal.RecordingError, match=r"column 'current_cmd_A', line 11: 'n/a' is not a number"):
        cal.load_recording(path)


def test_delay_without_the_current_command_is_an_error_only_when_asked(columns, tmp_path):
    path = _write(tmp_path / "rec.csv", columns, current_cmd_A=None)
    recording = cal.load_recording(path)
    with pytest.raises(cal.RecordingError, match="current_cmd_A"):
        cal.calibrate(recording, fit=("km", "delay_ms"), progress=False)
    names, _, notes = cal_fit._check_fit(None, None, recording)
    assert "delay_ms" not in names and any("current_cmd_A" in note for note in notes)


def test_quarc_mat_layout_reads_as_the_csv(columns, tmp_path):
    """First row time, then a row per signal, in any order given by a column map (MATLAB's rows)."""
    csv = cal.load_recording(_write(tmp_path / "rec.csv", columns))
    matrix = np.vstack(
        [
            columns["time_s"],
            columns["voltage_V"],
            columns["gap_meas_mm"] * 1e-3,
            columns["current_A"],
            columns["current_cmd_A"],
        ]
    )
    scipy.io.savemat(tmp_path / "rec.mat", {"maglev": matrix})
    mat = cal.load_recording(
        tmp_path / "rec.mat", {"voltage_V": 2, "gap_meas_m": 3, "current_A": 4, "current_cmd_A": 5}
    )
    for name in ("time_s", "gap_meas_m", "current_A", "voltage_V", "current_cmd_A"):
        np.testing.assert_allclose(getattr(mat, name), getattr(csv, name), rtol=1e-9, atol=1e-15)
    assert mat.ref_m is None and mat.rate_hz == csv.rate_hz
    with pytest.raises(ConfigError, match=r"column_map\['current_A'\]=9: matrix 'maglev' has rows 1–5"):
        cal.load_recording(tmp_path / "rec.mat", {"voltage_V": 2, "gap_meas_m": 3, "current_A": 9})
    with pytest.raises(cal.RecordingError, match="transpose"):
        scipy.io.savemat(tmp_path / "t.mat", {"maglev": matrix.T})
        cal.load_recording(tmp_path / "t.mat")
    scipy.io.savemat(tmp_path / "two.mat", {"a": matrix, "b": matrix})
    with pytest.raises(cal.RecordingError, match="mat_variable"):
        cal.load_recording(tmp_path / "two.mat")


def test_sensor_volts_are_read_with_quansers_gain(columns, tmp_path):
    volts = (0.014 - columns["gap_meas_mm"] * 1e-3) / 2.83e-3
    recording = cal.load_recording(_write(tmp_path / "rec.csv", columns, gap_meas_mm=None, sensor_V=volts))
    np.testing.assert_allclose(recording.gap_meas_m, columns["gap_meas_mm"] * 1e-3, atol=1e-12)


def test_sensor_equations_invert_each_other():
    gap = np.linspace(0.006, 0.013, 7)
    measured = cal.measured_gap_m(gap, 2.9e-3, 3e-4, 0.014, 2.83e-3)
    np.testing.assert_allclose(cal.true_gap_m(measured, 2.9e-3, 3e-4, 0.014, 2.83e-3), gap, atol=1e-15)
    sensor = twin.PositionSensor(
        twin.SensorParams(sensitivity_m_per_V=2.9e-3, offset_m=3e-4, noise_std_m=0.0, adc_bits=24), 0.014
    )
    np.testing.assert_allclose([sensor.measure(g) for g in gap], measured, atol=2e-9)


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_the_round_trip_is_one_command_each(tmp_path):
    """maglev run with perturbed constants writes a trace calibrate reads as a rig's log; the
    calibrated.toml it writes runs every scenario on the calibrated plant."""
    import json
    import subprocess
    import sys

    def maglev(*args):
        return subprocess.run([sys.executable, "-m", "maglev", *args], capture_output=True, text=True, cwd=tmp_path)

    truth = {"km": 7.0e-5, "coil_resistance_ohm": 9.0, "sensor_gain_mm_per_V": 2.9, "sensor_offset_mm": 0.3}
    made = maglev(
        "run",
        "servo",
        "--duration",
        "6",
        "--delay-ms",
        "2",
        "--quiet",
        "--out",
        "rig",
        *[arg for key, value in truth.items() for arg in ("--set", f"{key}={value}")],
    )
    assert made.returncode == 0, made.stderr
    fitted = maglev("calibrate", "rig/trace.csv", "--quiet", "--out", "cal")
    assert fitted.returncode == 0, fitted.stderr
    values = tomllib.loads((tmp_path / "cal" / "calibrated.toml").read_text())
    for key, value in truth.items():
        assert values[key] == pytest.approx(value, rel=0.01), key
    assert values["delay_ms"] == 2.0
    again = maglev("run", "servo", "--duration", "1", "--config", "cal/calibrated.toml", "--quiet", "--out", "again")
    assert again.returncode == 0, again.stderr
    config = json.loads((tmp_path / "again" / "metrics.json").read_text())["config"]
    assert config["km"] == values["km"] and config["sensor_offset_mm"] == values["sensor_offset_mm"]
    bad = maglev("calibrate", "rig/metrics.json", "--out", "nothing")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and not (tmp_path / "nothing").exists()


# ---- files a lab has (issue #36) ----------------------------------------------------------------


def test_a_semicolon_csv_with_decimal_commas_reads_as_the_comma_one(columns, tmp_path):
    """A European spreadsheet's export: semicolons between cells, commas in the numbers."""
    good = cal.load_recording(_write(tmp_path / "good.csv", columns))
    text = (tmp_path / "good.csv").read_text().replace(",", ";").replace(".", ",")
    (tmp_path / "euro.csv").write_text(text)
    euro = cal.load_recording(tmp_path / "euro.csv")
    for name in ("time_s", "gap_meas_m", "current_A", "voltage_V", "current_cmd_A", "ref_m"):
        np.testing.assert_array_equal(getattr(euro, name), getattr(good, name), err_msg=name)
    (tmp_path / "tabs.csv").write_text((tmp_path / "good.csv").read_text().replace(",", "\t"))
    np.testing.assert_array_equal(cal.load_recording(tmp_path / "tabs.csv").gap_meas_m, good.gap_meas_m)


def test_other_header_names_are_listed_with_the_column_option_to_map_them(columns, tmp_path):
    """Issue #36: "it has: none (map one with column_map)" listed none of the file's columns and
    named a Python option; the line lists them and suggests --column with the likely one."""
    renamed = {"Time [s]": columns["time_s"], "I_coil [A]": columns["current_A"], "U (V)": columns["voltage_V"]}
    renamed |= {"gap_meas_mm": columns["gap_meas_mm"]}
    path = tmp_path / "lab.csv"
    write_csv_atomic(path, renamed, fmt="%.10g")
    with pytest.raises(cal.RecordingError) as error:
        cal.load_recording(path)
    message = str(error.value)
    assert "\n" not in message and "Time [s], I_coil [A], U (V), gap_meas_mm" in message
    assert "--column time_s=Time [s]" in message and "column_map" not in message
    mapped = cal.load_recording(path, {"time_s": "Time [s]", "current_A": "I_coil [A]", "voltage_V": "U (V)"})
    np.testing.assert_allclose(mapped.current_A, columns["current_A"], rtol=1e-9)


SWAPS = {
    "current and voltage": ({"current_A": "voltage_V", "voltage_V": "current_A"}, "--column current_A=voltage_V"),
    "current and command": ({"current_A": "current_cmd_A", "current_cmd_A": "current_A"}, "current_cmd_A"),
    "gap and reference": ({"gap_meas_mm": "ref_mm", "ref_mm": "gap_meas_mm"}, "--column gap_meas_mm=ref_mm"),
}


@pytest.mark.parametrize("case", list(SWAPS))
def test_swapped_signals_are_told_apart_by_the_coils_law(case, columns, tmp_path):
    """Issue #36: swapped current and voltage were blamed on milliamperes.  The coil's law
    I[k+1] = a·I[k] + b·V[k] holds for the current and voltage only, and the sensor's noise is in
    the measured gap, not in the reference: the line names the swap."""
    swap, expected = SWAPS[case]
    path = _write(tmp_path / "rec.csv", columns, **{ours: columns[theirs] for ours, theirs in swap.items()})
    with pytest.raises(cal.RecordingError) as error:
        cal.load_recording(path)
    message = str(error.value)
    assert "look swapped" in message and expected in message and "milliamperes" not in message, message
    mapped = cal.load_recording(path, swap)  # said so, it reads
    np.testing.assert_allclose(mapped.current_A, columns["current_A"], rtol=1e-9)


@pytest.mark.parametrize("noise_std_mm", [0.0, 0.002])
def test_a_quiet_sensors_gap_is_not_taken_for_the_reference(noise_std_mm, tmp_path):
    """A gap read with less noise than an ADC count is mostly flat between counts (its median
    |second difference| 0) while eq. (37)'s reference curves: neither is a swap (the reference is
    not as rough as a sensor), so the recording reads as written."""
    columns = twin_recording(2.0, seed=9, noise_std_mm=noise_std_mm).columns
    recording = cal.load_recording(_write(tmp_path / "quiet.csv", columns))
    np.testing.assert_allclose(recording.gap_meas_m, columns["gap_meas_mm"] * 1e-3, rtol=1e-9)


def _matrix(columns, order):
    return np.vstack([columns["time_s"], *[columns[n] * (1e-3 if n == "gap_meas_m" else 1) for n in order]])


def test_a_mat_is_checked_by_its_values_and_simulinks_layouts_are_read(columns, tmp_path):
    """Rows in another order are named by their values (not fitted as nonsense); a Simulink "To
    Workspace" structure with time and one vector per signal read as QUARC's matrix is."""
    quarc = ["gap_meas_mm", "current_A", "voltage_V", "ref_mm", "current_cmd_A"]
    scipy.io.savemat(tmp_path / "good.mat", {"maglev": _matrix(columns, quarc)})
    good = cal.load_recording(tmp_path / "good.mat")
    shuffled = ["voltage_V", "ref_mm", "current_A", "current_cmd_A", "gap_meas_mm"]
    scipy.io.savemat(tmp_path / "shuffled.mat", {"maglev": _matrix(columns, shuffled)})
    with pytest.raises(cal.RecordingError) as error:
        cal.load_recording(tmp_path / "shuffled.mat")
    expected = (
        "--column gap_meas_mm=6 --column current_A=4 --column voltage_V=2 --column ref_mm=3 --column current_cmd_A=5"
    )
    assert "not in QUARC's order" in str(error.value) and expected in str(error.value), str(error.value)
    values = np.column_stack([columns[n] for n in quarc])
    structure = {"time": columns["time_s"][:, None], "signals": {"values": values, "dimensions": 5}, "blockName": "x"}
    scipy.io.savemat(tmp_path / "simulink.mat", {"maglev_out": structure})
    vectors = {"time": columns["time_s"], "gap_meas_mm": columns["gap_meas_mm"], "I_coil": columns["current_A"]}
    vectors |= {"voltage": columns["voltage_V"]}
    scipy.io.savemat(tmp_path / "vectors.mat", vectors)
    for name in ("simulink.mat", "vectors.mat"):
        read = cal.load_recording(tmp_path / name)
        for field in ("time_s", "gap_meas_m", "current_A", "voltage_V"):
            np.testing.assert_array_equal(getattr(read, field), getattr(good, field), err_msg=(name, field))
    scipy.io.savemat(tmp_path / "other.mat", {"a": np.ones((3, 3)), "b": np.ones((4, 4)), "s": {"x": 1.0}})
    with pytest.raises(cal.RecordingError, match="Simulink To Workspace structure with time"):
        cal.load_recording(tmp_path / "other.mat")
