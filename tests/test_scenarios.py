"""Scenario metrics, with thresholds from physics and the design (short runs)."""

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from maglev.api import run_scenario_to
from maglev.outputs import CSV_COLUMNS, trace_table
from maglev.scenarios import registry
from maglev.scenarios.compare import error_spectrum
from maglev.scenarios.metrics import cumulative_power_spectrum, recovery_time_s
from maglev.scenarios.scenario import quick, run_scenario
from maglev.scenarios.servo import predicted_error_m, tracking_windows
from maglev.sim.config import RunConfig
from maglev.sim.runner import run

EXPECTED_STATUS = {
    "servo": {"ok"},
    "regulatory": {"ok"},
    "compare": {"ok"},
    "imc-unstable": {"ball_dropped", "hit_magnet", "diverged"},
}


@pytest.fixture(scope="module")
def quick_results():
    return {name: run_scenario(quick(s), progress=False) for name, s in registry.BUILTIN.items()}


@pytest.mark.parametrize("name", list(registry.BUILTIN))
def test_every_scenario_runs_to_its_end_with_finite_values(quick_results, name):
    result = quick_results[name]
    for variant, run_result, metrics in result.runs:
        trace = run_result.trace
        assert all(np.all(np.isfinite(col)) for col in trace_table(run_result).values())
        if name in EXPECTED_STATUS:
            assert run_result.outcome.status.value in EXPECTED_STATUS[name], variant.label
        if run_result.outcome.status.value == "ok":
            assert len(trace) == run_result.config.samples
        json.dumps(metrics, allow_nan=False)  # every metric is a finite number, a string or None


@pytest.mark.parametrize("controller", ["eimc", "piv", "lqr"])
def test_servo_error_is_what_the_linearised_loop_predicts(controller):
    """With an ideal sensor the tracking error follows the linear closed loop (the implemented
    controller, current loop and the twin's linearisation at 9 mm): eq. (14) for the EIMC.
    The nonlinearity over the ±1.5 mm pattern may change the peak-to-peak by a few percent."""
    config = RunConfig(controller=controller, ideal_sensor=True, duration_s=15.0)
    result = run(config, progress=False)
    _, tracking = tracking_windows(result)
    twin_p2p = np.ptp(result.error_m[tracking])
    predicted_p2p = np.ptp(predicted_error_m(result)[tracking])
    assert twin_p2p == pytest.approx(predicted_p2p, rel=0.05)


def test_eimc_servo_lag_is_set_by_lambda(maglev_scenario):
    """Eq. (14): y/r ≈ 1/(λs + 1) below the plant's 57 rad/s, so the error on the eq. (37)
    pattern grows with λ, and roughly in proportion at these frequencies (ωλ < 1)."""
    p2p = {
        lam: maglev_scenario(
            "servo", "eimc", controller_params={"lambda_s": lam}, ideal_sensor=True, duration_s=10.0
        ).metrics["tracking_p2p_error_mm"]
        for lam in (0.1, 0.2)
    }
    assert p2p[0.2] > 1.4 * p2p[0.1]


def test_regulatory_returns_to_the_set_point(quick_results):
    for _variant, result, metrics in quick_results["regulatory"].runs:
        assert metrics["recovery_time_s"] is not None and metrics["recovery_time_s"] < 3.0
        e_end = np.abs(result.error_m[-500:]) * 1e3
        assert e_end.max() < 0.05  # back within 0.05 mm, with sensor noise (σ = 0.005 mm)
        # the 0.2 mm output disturbance moves the true ball by about 0.2 mm (integral action)
        assert 0.15 < metrics["peak_deviation_mm"] < 1.0


@pytest.mark.parametrize("duration_s", [3.0, 7.0])  # ends before the 6–8 s disturbance, and within it
def test_a_run_that_does_not_outlast_the_disturbance_has_no_disturbance_metrics(maglev_scenario, duration_s):
    """No peak, no IAE and no recovery where the run never saw the disturbance end: None (shown
    "—"), not the 0 s recovery and 0 mm·s IAE an empty window sums to; the steady error before
    it is still measured; and the λ comparison, having nothing to compare, is empty."""
    quick = registry.get("regulatory").quick
    outcome = maglev_scenario("regulatory", ideal_sensor=True, **(quick | {"duration_s": duration_s}))
    for run_ in outcome.runs:
        m = run_.metrics
        assert m["peak_deviation_mm"] is m["recovery_time_s"] is m["iae_mm_s"] is None, m
        assert m["steady_error_before_mm"] is not None
    assert outcome.combined == {}


def test_lambda_comparison_in_one_test(maglev_scenario):
    outcome = maglev_scenario("regulatory", ideal_sensor=True, **registry.get("regulatory").quick)
    labels = [run_.label for run_ in outcome.runs]
    assert labels == ["EIMC, λ = 0.17 s", "EIMC, λ = 0.2 s"]  # each run named by its controller too
    combined = outcome.combined
    assert combined["smaller_iae"] in labels and combined["smaller_peak_deviation"] in labels
    expected = combined["smaller_iae"] if combined["smaller_iae"] == combined["smaller_peak_deviation"] else "neither"
    assert combined["better_rejection"] == expected
    # eq. (15): the slower IMC filter removes the disturbance more slowly
    assert (
        outcome["EIMC, λ = 0.2 s"].metrics["recovery_time_s"] > outcome["EIMC, λ = 0.17 s"].metrics["recovery_time_s"]
    )


def test_lambda_means_nothing_to_piv(maglev_scenario):
    """The regulatory scenario's λ variants collapse into one run for a controller without λ."""
    outcome = maglev_scenario("regulatory", "piv", **registry.get("regulatory").quick)
    assert [run_.label for run_ in outcome.runs] == ["PIV"] and outcome.combined == {}


def test_cps_at_nyquist_is_the_variance(quick_results):
    """Parseval: CPS at the Nyquist frequency equals the error's variance within 1 %."""
    for _, result, _metrics in quick_results["compare"].runs:
        f, cps, variance = error_spectrum(result)
        assert f[-1] == pytest.approx(result.config.rate_hz / 2)
        assert cps[-1] == pytest.approx(variance, rel=0.01)
        # what the scenario reports (its consumer) says the same: the 1 Hz value below the whole variance
        assert _metrics["cps_at_1Hz_mm2"] <= _metrics["cps_at_nyquist_mm2"]
        assert _metrics["cps_at_nyquist_mm2"] == pytest.approx(_metrics["error_variance_mm2"], rel=0.01)


def test_cps_of_a_pure_sine_sits_at_its_frequency():
    dt = 1e-3
    t = np.arange(40000) * dt
    x = 0.3 * np.sin(2 * np.pi * 2.0 * t)
    f, _, cps = cumulative_power_spectrum(x, dt)
    assert cps[-1] == pytest.approx(0.045, rel=1e-3)  # a²/2
    assert np.interp(1.5, f, cps) < 0.01 * cps[-1] and np.interp(2.5, f, cps) > 0.99 * cps[-1]


def test_delay_scenario_reports_the_lost_ball_with_its_time():
    outcome = run_scenario(quick(registry.get("delay")), progress=False)
    by = {v.label: (r, m) for v, r, m in outcome.runs}
    result, metrics = by["EIMC, 30 ms added"]
    # 30 ms is 1.7·τ₁: the linearised loop is unstable, and the twin says so
    assert metrics["linear_stable"] is False
    assert result.outcome.status.value != "ok" and metrics["lost_at_s"] is not None
    assert metrics["stable"] is False


def test_imc_unstable_loses_the_ball_at_the_ball_pole_rate(quick_results):
    ((_, result, metrics),) = quick_results["imc-unstable"].runs
    assert result.outcome.status.value != "ok"
    assert metrics["gap_growth_rate_1_s"] == pytest.approx(metrics["ball_pole_rad_s"], rel=0.25)


def test_a_tie_is_a_tie():
    from maglev.scenarios.regulatory import compare_lambdas
    from maglev.scenarios.scenario import Variant

    same = {"peak_deviation_mm": 0.4, "iae_mm_s": 0.5}
    runs = [(Variant("λ = 0.17 s", "lambda-0.17"), None, same), (Variant("λ = 0.2 s", "lambda-0.2"), None, dict(same))]
    assert compare_lambdas(runs) == {"smaller_peak_deviation": "tie", "smaller_iae": "tie", "better_rejection": "tie"}


def test_the_recovery_band_is_three_adc_counts():
    """Below one ADC count (0.0138 mm) the band would be decided by quantisation and noise."""
    from maglev.scenarios.regulatory import RECOVERY_BAND_MM

    assert pytest.approx(3 * 2.83 * 20 / 4096, rel=1e-9) == RECOVERY_BAND_MM


def test_recovery_time_definition():
    t = np.arange(10) * 1.0
    e = np.array([0, 0, 5, 5, 0.5, 0, 0, 0, 0, 0])
    assert recovery_time_s(t, e, after_s=3.0, band=1.0) == 1.0
    assert recovery_time_s(t, e, after_s=5.0, band=1.0) == 0.0
    assert math.isinf(recovery_time_s(t, np.ones(10) * 2, after_s=0.0, band=1.0))


def test_outputs_are_written(tmp_path):
    outcome, _ = run_scenario_to("servo", {"duration_s": 2.0}, tmp_path, progress=False)
    header = (tmp_path / "trace.csv").read_text().splitlines()[0].split(",")
    assert header == [name for name, _, _ in CSV_COLUMNS]
    rows = (tmp_path / "trace.csv").read_text().splitlines()[1:]
    assert len(rows) == 2000
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("scenario", "controller", "config", "metrics", "status", "t_end_s", "wall_time_s", "realtime_factor"):
        assert key in metrics
    assert metrics["status"] == "ok"
    assert (tmp_path / "figure.png").stat().st_size > 10000
    assert outcome.runs[0][1].realtime_factor > 1


def test_multi_variant_scenarios_write_one_directory_per_variant(tmp_path):
    run_scenario_to("compare", {"duration_s": 0.5}, tmp_path, progress=False)  # the layout, not the physics
    assert (tmp_path / "eimc" / "trace.csv").exists() and (tmp_path / "piv" / "trace.csv").exists()
    combined = json.loads((tmp_path / "metrics.json").read_text())
    assert [r["variant"] for r in combined["runs"]] == ["EIMC", "PIV"]


# ---- a user's own experiment: the extension paths of the controllers' registry ------------------
#: a scenario as a user's package would write it: the ball held at 9 mm, EIMC against PIV
USER_SCENARIO = textwrap.dedent(
    """
    import numpy as np

    from maglev.scenarios.scenario import Scenario, Variant
    from maglev.sim.config import RunConfig


    def hold_metrics(result):
        return {"max_abs_error_mm": float(np.max(np.abs(result.error_m)) * 1e3)}


    SCENARIO = Scenario(
        name="hold",
        title="Hold the ball at 9 mm",
        description="Levitating in equilibrium at 9 mm; only the sensor's noise and quantisation excite it.",
        base=RunConfig(reference="setpoint", setpoint_mm=9.0, initial="levitating", duration_s=0.5),
        metrics=hold_metrics,
        variants=(Variant("EIMC", "eimc", {"controller": "eimc"}), Variant("PIV", "piv", {"controller": "piv"})),
    )
    """
)


@pytest.fixture
def user_package(tmp_path):
    """``myexp`` on a path of its own, installed as a distribution whose entry point names
    ``myexp:SCENARIO`` "hold" in the ``maglev.scenarios`` group."""
    (tmp_path / "myexp").mkdir()
    (tmp_path / "myexp" / "__init__.py").write_text(USER_SCENARIO)
    info = tmp_path / "myexp-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: myexp\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[maglev.scenarios]\nhold = myexp:SCENARIO\n")
    return tmp_path


def _maglev(*args, cwd):
    env = os.environ | {"PYTHONPATH": str(cwd)}
    return subprocess.run([sys.executable, "-m", "maglev", *args], cwd=cwd, env=env, capture_output=True, text=True)


def _held(metrics: dict) -> None:
    """Held within three ADC counts (the regulatory scenario's settling band): nothing but the
    sensor's σ = 0.005 mm noise and its 0.0138 mm counts move a ball held in equilibrium."""
    from maglev.scenarios.regulatory import RECOVERY_BAND_MM

    assert metrics["status"] == "ok"
    assert 0 < metrics["metrics"]["max_abs_error_mm"] < RECOVERY_BAND_MM


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_an_installed_scenario_runs_through_run_sweep_view_and_list(user_package):
    cwd = user_package
    listed = _maglev("list", cwd=cwd)
    assert listed.returncode == 0 and "hold" in listed.stdout and "Hold the ball at 9 mm" in listed.stdout
    ran = _maglev("run", "hold", "--out", "r", cwd=cwd)
    assert ran.returncode == 0, ran.stderr
    for slug in ("eimc", "piv"):
        _held(json.loads((cwd / "r" / slug / "metrics.json").read_text()))
    swept = _maglev("sweep", "hold", "--grid", "delay_ms=0,2", "--workers", "1", "--out", "s", cwd=cwd)
    assert swept.returncode == 0, swept.stderr
    import pandas as pd

    rows = pd.read_csv(cwd / "s" / "sweep.csv")
    assert len(rows) == 4 and set(rows["status"]) == {"ok"}  # 2 delays × EIMC and PIV
    viewed = _maglev("view", "hold", "--html", "hold.html", "--no-wait", "--quiet", "--out", "v", cwd=cwd)
    assert viewed.returncode == 0, viewed.stderr
    assert (cwd / "hold.html").stat().st_size > 10000
    # module:attr names the same scenario without installing it
    direct = _maglev("run", "myexp:SCENARIO", "--controller", "piv", "--out", "m", cwd=cwd)
    assert direct.returncode == 0, direct.stderr
    _held(json.loads((cwd / "m" / "metrics.json").read_text()))


def test_a_registered_scenario_runs_by_name_in_process_and_in_sweep_workers(user_package, monkeypatch):
    import maglev
    from maglev.sweep import grid_points, make_executor, run_sweep, sweep_points

    monkeypatch.syspath_prepend(str(user_package))
    monkeypatch.setattr(registry, "_LOCAL", {})
    from myexp import SCENARIO

    assert maglev.register_scenario(SCENARIO, "my-hold") == "my-hold"
    assert "my-hold" in registry.SCENARIOS and registry.get("my-hold") is SCENARIO
    outcome = maglev.run("my-hold")
    assert [member.label for member in outcome.runs] == ["EIMC", "PIV"]
    for member in outcome.runs:
        _held({"status": member.status.value, "metrics": member.metrics})
    points = sweep_points(registry.get("my-hold"), {}, grid_points({"delay_ms": [0.0, 2.0]}))
    executor, _ = make_executor(1)  # a forked worker: it has the registration
    with executor:
        rows = run_sweep("my-hold", {}, points, executor, progress=False)
    assert len(rows) == 4 and {row["status"] for row in rows} == {"ok"}


@pytest.mark.parametrize(
    "name, says",
    [
        ("nope", "must be one of servo, regulatory"),
        ("myexp:MISSING", "cannot import 'myexp:MISSING'"),
        ("myexp:hold_metrics", "is a function, not a Scenario"),
    ],
)
def test_a_bad_scenario_name_is_one_line_naming_it(user_package, name, says):
    from tests.support.cli import in_process

    proc = in_process("run", name, cwd=user_package)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and f"scenario = {name!r}" in proc.stderr and says in proc.stderr


def test_a_built_in_name_cannot_be_registered_over():
    from maglev.sim.errors import ConfigError

    with pytest.raises(ConfigError, match="scenario name = 'servo'"):
        registry.register_scenario(registry.get("step"), "servo")


def test_every_run_is_named_by_its_controller():
    """With --against, the main controller's variants carry its name as the others do; a single
    run is its controller's column, not "run"; slugs stay what the claims find runs by."""
    delay = registry.get("delay")
    configs = delay.configs({"controller": "mpc"}, against=("lqr",))
    assert [v.label for v, _ in configs] == [
        "MPC, 10 ms added",
        "MPC, 30 ms added",
        "LQR, 10 ms added",
        "LQR, 30 ms added",
    ]
    assert [v.slug for v, _ in configs][:2] == ["delay-10ms", "delay-30ms"]
    ((single, _),) = registry.get("servo").configs({"controller": "lqr"})
    assert (single.label, single.slug) == ("LQR", "run")
    # side by side, each run's directory is its slug: the unnamed variant's is its controller's, not run/
    assert [v.slug for v, _ in registry.get("servo").configs(against=("piv",))] == ["eimc", "piv"]
    step = [v.label for v, _ in registry.get("step").configs(against=("lqr",))]
    assert step == ["EIMC", "PIV", "LQR"]  # variants that choose the controller are named by it already
