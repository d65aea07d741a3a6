"""Determinism, safe outputs and property-based checks over scenario configurations."""

import json
import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maglev.api import run_scenario_to
from maglev.outputs import trace_table
from maglev.scenarios import registry
from maglev.scenarios.servo import servo_metrics
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.runner import prepare, run
from tests.support.cli import OnATerminal

SHORT = {"duration_s": 1.5}


def test_same_seed_gives_a_byte_identical_trace(tmp_path):
    scenario = registry.get("servo")
    for name in ("a", "b"):
        run_scenario_to(scenario.name, SHORT | {"seed": 7}, tmp_path / name, progress=False)
    assert (tmp_path / "a" / "trace.csv").read_bytes() == (tmp_path / "b" / "trace.csv").read_bytes()


def test_a_different_seed_changes_only_the_noise():
    a = run(RunConfig(seed=1, **SHORT), progress=False)
    b = run(RunConfig(seed=2, **SHORT), progress=False)
    np.testing.assert_array_equal(a.trace["time_s"], b.trace["time_s"])
    np.testing.assert_array_equal(a.trace["ref_m"], b.trace["ref_m"])
    assert not np.array_equal(a.trace["gap_meas_m"], b.trace["gap_meas_m"])
    # with no noise there is nothing for the seed to change
    ideal_a = run(RunConfig(seed=1, ideal_sensor=True, **SHORT), progress=False)
    ideal_b = run(RunConfig(seed=2, ideal_sensor=True, **SHORT), progress=False)
    for column in ideal_a.trace.columns:
        np.testing.assert_array_equal(ideal_a.trace[column], ideal_b.trace[column])


# ---- invalid input at the CLI: exit 2 and a message naming the field ---------------------------
INVALID = [
    (["--set", "mass_kg=0"], "mass_kg"),
    (["--set", "mass_kg=-0.1"], "mass_kg"),
    (["--set", "km=0"], "km"),
    (["--set", "km=-1e-5"], "km"),
    (["--set", "coil_resistance_ohm=0"], "coil_resistance_ohm"),
    (["--rate", "750"], "rate_hz"),  # 1.33 ms is not a whole number of 1 ms physics steps
    (["--lambda", "0"], "lambda"),
    (["--lambda", "-0.2"], "lambda"),
    (["--delay-ms", "-5"], "delay"),
    (["--set", "controller.theta_ms=-1"], "controller.theta_ms"),
    (["--set", "controller.k2_theta_ms=30"], "k2_theta"),  # θ/τ₁ = 1.7, outside eq. (24)
    (["--set", "setpoint_mm=0"], "setpoint_mm"),
    (["--set", "setpoint_mm=15"], "setpoint_mm"),
    (["--set", "controller.design_gap_mm=20"], "controller.design_gap_mm"),
    (["--set", "controller.colour=1"], "controller.colour"),
    (["--controller", "piv", "--lambda", "0.2"], "controller.lambda_s"),
    (["--delay-ms", "1e6"], "delay_ms"),
    (["--duration", "0"], "duration"),
    (["--duration", "7200"], "duration_s"),
    (["--controller", "nosuch"], "controller"),
    (["--set", "lambda=fast"], "controller.lambda_s"),
    (["--set", "seed=1.5"], "seed"),
    (["--set", "ideal_sensor=maybe"], "ideal_sensor"),
    (["--set", "fault_dropout=sometimes"], "fault_dropout"),
    (["--set", "fault_lost_sample_prob=2"], "fault_lost_sample_prob"),
    (["--set", "colour=red"], "colour"),
]


@pytest.mark.parametrize("args, field", INVALID, ids=[" ".join(a) for a, _ in INVALID])
def test_invalid_input_exits_2_naming_the_field(tmp_path, maglev_cli, args, field):
    out = tmp_path / "out"
    proc = maglev_cli.here("run", "servo", *args, "--out", out, "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert field in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_long_run_is_allowed_with_force():
    config = RunConfig(duration_s=7200.0, force=True)
    assert config.samples == 7_200_000


# ---- safe outputs --------------------------------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_run_leaves_nothing_half_written(tmp_path, maglev_cli, sig):
    """Killed mid-simulation (the progress bar has moved), a run leaves no metrics or complete ones."""
    out = tmp_path / "killed"
    # Ctrl-C as at a terminal: a shell's background job inherits SIGINT ignored, and Python then
    # (rightly) never raises KeyboardInterrupt.  300 s simulated is some seconds of wall time: killed at 1 %.
    # On a terminal: the progress bar is drawn only there.
    run = OnATerminal(
        "run",
        "servo",
        "--duration",
        "300",
        "--out",
        out,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for_progress(run)
    run.proc.send_signal(sig)
    code, stderr = run.finish(timeout_s=60)
    if sig == signal.SIGINT:
        assert code == 130 and "interrupted" in stderr
    else:
        assert code == -signal.SIGKILL
    metrics = out / "metrics.json"
    if metrics.exists():
        json.loads(metrics.read_text())  # complete, or it would not parse
    assert not list(out.glob("*.json")) or metrics.exists()


def _wait_for_progress(run: OnATerminal, percent: int = 1) -> None:
    """Read the progress bar (its terminal, carriage-return separated) until it shows ``percent`` %."""
    while run.proc.poll() is None:
        run.read()
        if re.search(rf"\b([{percent}-9]|\d\d)%\|", run.seen):
            return
    pytest.fail(f"the run ended before it was under way: {run.seen[-300:]}")


def test_a_command_draws_no_progress_bar_into_a_pipe(maglev_cli, tmp_path):
    """A run's stderr piped (a log file, CI): no bar, whose redraws would be lines of carriage
    returns; on a terminal it is drawn (the test above waits for it).  The run lasts well over
    the bar's one-second delay (120 s simulated at some 50-100× real time), or no bar would be
    drawn anyway."""
    done = maglev_cli("run", "servo", "--duration", "120", "--out", tmp_path / "o", cwd=tmp_path)
    assert done.returncode == 0 and "\r" not in done.stderr and "%|" not in done.stderr, done.stderr


def test_an_atomic_write_killed_at_any_moment_leaves_the_old_or_the_new_file(tmp_path):
    """SIGKILL while metrics.json is being rewritten, again and again: the file always parses,
    as the whole old or the whole new payload (``write_json_atomic``: temporary file, rename)."""
    target = tmp_path / "metrics.json"
    code = (
        "import sys, itertools\n"
        "from pathlib import Path\n"
        "from maglev.outputs import write_json_atomic\n"
        "target = Path(sys.argv[1])\n"
        "for n in itertools.count():\n"
        "    write_json_atomic(target, {'n': n, 'rows': list(range(200_000))})\n"
    )
    for attempt in range(5):
        proc = subprocess.Popen([sys.executable, "-c", code, str(target)])
        deadline = time.monotonic() + 60
        while not target.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.05 + 0.13 * attempt)  # kill at different points of the write cycle
        proc.kill()
        proc.wait()
        payload = json.loads(target.read_text())
        assert payload["rows"][-1] == 199_999
        assert not [p for p in tmp_path.iterdir() if p.name != "metrics.json"], "a temporary file was left behind"


# ---- property-based: every configuration is rejected clearly or runs to a status --------------
#: the names an error may use for a drawn key (the option's own, or the field it sets)
ALSO_NAMED = {"lambda": ("controller.lambda_s", "lambda"), "rate_hz": ("rate",), "delay_ms": ("delay",)}

configs = st.fixed_dictionaries(
    {
        "controller": st.sampled_from(["eimc", "piv", "imc", "pid"]),
        "lambda": st.one_of(st.floats(0.02, 1.0), st.just(0.0)),
        "rate_hz": st.sampled_from([1000.0, 500.0, 250.0, 750.0]),
        "duration_s": st.floats(0.05, 0.6),
        "delay_ms": st.sampled_from([0.0, 2.0, 4.0, 30.0, 1.5]),
        "noise_std_mm": st.sampled_from([0.0, 0.005, 0.05]),
        "ideal_sensor": st.booleans(),
        "initial": st.sampled_from(["post", "levitating"]),
        "reference": st.sampled_from(["servo", "setpoint"]),
        "setpoint_mm": st.floats(3.0, 13.0),
        "disturbance": st.sampled_from(["none", "output", "force", "input"]),
        "disturbance_start_s": st.floats(0.0, 0.3),
        "disturbance_end_s": st.floats(0.0, 0.6),
        "mass_kg": st.one_of(st.none(), st.floats(-0.01, 0.1)),
        "fault_dropout": st.sampled_from(["none", "stuck", "zero"]),
        "fault_spike_mm": st.sampled_from([0.0, 0.2]),
        "fault_lost_sample_prob": st.floats(0.0, 1.0),
        "fault_voltage_limit_V": st.one_of(st.none(), st.floats(1.0, 30.0)),
        "fault_start_s": st.floats(0.0, 0.3),
        "fault_end_s": st.floats(0.0, 0.6),
    }
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs)
def test_every_configuration_is_rejected_clearly_or_runs_to_a_status(values):
    if values["controller"] != "eimc" and values["controller"] != "imc":
        values.pop("lambda")  # λ means nothing to PIV (and "pid" is refused by its name)
    try:
        ((_, config),) = registry.get("servo").configs(values)
        prepared = prepare(config)
    except ConfigError as error:
        text = str(error)
        names = [alias for key in values for alias in (key, *ALSO_NAMED.get(key, ()))]
        # an error names a setting this configuration set (θ/τ₁ is eq. (24)'s ratio of two of them)
        assert any(name in text for name in names) or "θ/τ₁" in text, text
        return
    result = run(prepared, progress=False)
    assert result.outcome.status.value in ("ok", "ball_dropped", "hit_magnet", "diverged")
    for name, column in trace_table(result).items():
        assert np.all(np.isfinite(column)), name
    if len(result.trace):
        json.dumps(servo_metrics(result), allow_nan=False)
    assert math.isfinite(result.outcome.t_end_s)


# ---- settings from a file -------------------------------------------------------------------------
def _run_with_config(maglev_cli, tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "out"
    return maglev_cli.here("run", "servo", "--config", path, "--out", out, "--quiet"), out


def test_a_settings_file_is_applied(tmp_path, maglev_cli):
    proc, out = _run_with_config(
        maglev_cli,
        tmp_path,
        "run.toml",
        'lambda = 0.17\nduration_s = 1.0\nideal_sensor = true\n[controller]\nname = "eimc"\ntheta_ms = 2\n',
    )
    assert proc.returncode == 0, proc.stderr
    config = json.loads((out / "metrics.json").read_text())["config"]
    assert (config["controller"], config["duration_s"], config["ideal_sensor"]) == ("eimc", 1.0, True)
    assert (config["controller_params"]["lambda_s"], config["controller_params"]["theta_ms"]) == (0.17, 2.0)


@pytest.mark.parametrize(
    "name, text, field",
    [
        ("a.toml", 'duration_s = "long"\n', "duration_s"),
        ("b.toml", "colour = 1\n", "colour"),
        ("c.toml", "ideal_sensor = 3\n", "ideal_sensor"),
        ("d.toml", "x = [\n", "TOML"),
        ("e.json", '{"rate_hz": 300}', "rate_hz"),
        ("f.json", "[1, 2]", "table"),
        ("g.toml", "[fault]\nmass_kg = 1\n", "fault"),
        ("h.toml", '[controller]\nname = "piv"\nlambda_s = 0.2\n', "controller.lambda_s"),
    ],
)
def test_a_bad_settings_file_is_rejected_naming_the_field(tmp_path, maglev_cli, name, text, field):
    proc, out = _run_with_config(maglev_cli, tmp_path, name, text)
    assert proc.returncode == 2 and field in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_missing_settings_file_is_a_clear_error(tmp_path, maglev_cli):
    proc = maglev_cli.here("run", "servo", "--config", tmp_path / "no.toml")
    assert proc.returncode == 2 and "cannot read" in proc.stderr
