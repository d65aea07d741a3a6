"""The Python API (``import maglev``): typed results, keyword options, identity of objects."""

import json

import numpy as np
import pytest

import maglev
from maglev.sim.errors import ConfigError

SHORT = {"duration_s": 0.1, "ideal_sensor": True}


class Hold:
    """Commands one fixed current [A], whatever the gap (the ball stays on the post below 2 A)."""

    dt = 1e-3

    def __init__(self, current_A):
        self.current_A = current_A

    def reset(self, initial_gap_m=None):
        pass

    def step(self, t_s, ref_m, gap_meas_m):
        return self.current_A


def test_two_objects_of_one_class_are_two_runs_each_commanding_its_own_current():
    result = maglev.run("servo", controller=Hold(0.5), against=[Hold(1.5)], **SHORT)
    assert len(result.runs) == 2 and len(set(result.labels)) == 2
    commands = [np.unique(run.trace["current_cmd_A"]) for run in result.runs]
    np.testing.assert_array_equal(commands[0], [0.5])
    np.testing.assert_array_equal(commands[1], [1.5])


def test_the_same_object_twice_is_one_controller():
    hold = Hold(0.5)
    result = maglev.run("servo", controller=hold, against=[hold], **SHORT)
    assert len(result.runs) == 1


def test_a_run_is_labelled_and_typed_and_its_trace_a_mapping_of_named_columns():
    result = maglev.run("servo", controller="piv", **SHORT)
    assert isinstance(result, maglev.ScenarioRuns) and isinstance(result.runs[0], maglev.Run)
    run = result["PIV"]
    assert run.status == result.status == "ok" and run.ok
    assert run.t_end_s == pytest.approx(SHORT["duration_s"] - 1e-3)  # the last sample's time
    assert "gap_m" in run.trace and "no_such_column" not in run.trace
    assert set(run.trace) >= {"time_s", "gap_m", "current_A", "voltage_V"}
    assert run.trace.samples == round(SHORT["duration_s"] / 1e-3) == len(run.trace["gap_m"])
    assert run.config.controller == "piv" and "tracking_rms_error_mm" in run.metrics
    with pytest.raises(KeyError, match="gap_m"):  # the error lists the columns there are
        run.trace["gap_mm"]
    with pytest.raises(KeyError, match="PIV"):
        result["nosuch"]


def test_options_are_keyword_only_and_errors_name_the_argument(tmp_path):
    with pytest.raises(TypeError):
        maglev.run("servo", "piv", ["eimc"])  # against is keyword-only
    with pytest.raises(ConfigError, match="against"):
        maglev.run("servo", against="piv", **SHORT)
    with pytest.raises(ConfigError, match="duration_s"):
        maglev.run("servo", duration_s=-1)
    with pytest.raises(ConfigError, match="gap_mm"):
        maglev.linearize(gap_mm=-3)
    with pytest.raises(ConfigError, match="rate_hz"):
        maglev.design("eimc", rate_hz=0)
    # a controller's own parameter given as a run setting: where it goes (``lambda`` is no keyword)
    with pytest.raises(ConfigError, match=r"'lambda_s'; it is a parameter of eimc: .*controller_params=\{'lambda_s'"):
        maglev.run("servo", lambda_s=0.1)
    with pytest.raises(ConfigError, match=r"'lambda_s'; allowed: "):  # not PIV's: the settings there are
        maglev.run("servo", controller="piv", lambda_s=0.1)


def test_run_out_dir_refuses_a_non_empty_directory_unless_forced(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="out_dir.*force=True"):
        maglev.run("servo", controller="piv", out_dir=out, **SHORT)
    assert (out / "keep.txt").exists()
    result = maglev.run("servo", controller="piv", out_dir=out, force=True, **SHORT)
    assert result.out_dir == out and (out / "keep.txt").read_text() == "mine"  # force overwrites only what it writes
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


def test_design_and_linearize_return_what_the_commands_print():
    design = maglev.design("eimc", rate_hz=1000)
    assert isinstance(design, maglev.Design) and design.dt_s == pytest.approx(1e-3)
    assert design.as_dict()["controller"] == "eimc" and design.rows
    from tests.support.cli import in_process

    lin = maglev.linearize(gap_mm=6)
    printed = in_process("linearize", "--gap-mm", "6")
    assert printed.returncode == 0 and printed.stdout.strip() == lin.text.strip()  # the command prints it
    assert json.loads(in_process("linearize", "--gap-mm", "6", "--json").stdout) == json.loads(json.dumps(lin.data))
    chain = maglev.linearize(gap_mm=6, chain=True, rate_hz=500)
    assert chain.chain and chain.rate_hz == 500


def test_analyze_returns_the_summary_and_writes_only_when_asked(tmp_path):
    result = maglev.analyze(controller="eimc")
    assert result.out_dir is None and result.summary["config"]["controller"] == "eimc" and result.text
    written = maglev.analyze(controller="piv", out_dir=tmp_path / "a")
    assert {p.name for p in (tmp_path / "a").iterdir()} == {"analysis.json", "bode.png", "sensitivity.png"}
    assert written.out_dir == tmp_path / "a"


def test_the_package_names_its_api_and_its_version():
    from importlib.metadata import version

    assert maglev.__version__ == version("maglev-twin")
    manual = maglev.__doc__ or ""
    for name in maglev.__all__:  # the package's manual names every export (its consumer, a reader)
        assert name in manual, name
    assert {"run", "analyze", "design", "linearize", "sweep_scenario", "calibrate_recording"} <= set(maglev.__all__)


def test_sweep_scenario_runs_every_point_of_the_grid():
    sweep = maglev.sweep_scenario("servo", grid={"controller": ["piv", "eimc"]}, workers=1, **SHORT)
    assert sorted(row["controller"] for row in sweep.rows) == ["eimc", "piv"]
    assert all(row["status"] == "ok" for row in sweep.rows)
    with pytest.raises(ConfigError, match="sweep_seed"):
        maglev.sweep_scenario("servo", vary={"mass_kg": 10}, monte_carlo=2, sweep_seed=-1, **SHORT)


def test_maglev_scenarios_is_the_subpackage_in_every_interpreter_and_the_mapping_has_its_own_name():
    """It had been the mapping in a fresh interpreter and the subpackage after ``maglev.run``."""
    import subprocess
    import sys

    code = (
        "import maglev, types\n"
        "first = maglev.scenarios\n"
        "import maglev.scenarios.registry\n"  # what maglev.run imports first
        "assert isinstance(first, types.ModuleType) and first is maglev.scenarios, first\n"
        "assert maglev.SCENARIOS['servo'].name == 'servo'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-600:]
