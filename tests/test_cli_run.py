"""``maglev run``, ``list`` and ``report`` from the command line."""

import json
import subprocess
import sys

import pytest


def maglev(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "maglev", *args], capture_output=True, text=True, cwd=cwd)


def test_list_shows_scenarios_and_controllers():
    out = maglev("list").stdout
    for name in ("servo", "regulatory", "delay", "compare", "imc-unstable", "eimc", "piv", "imc"):
        assert name in out


def test_run_with_options_writes_outputs_and_prints_a_table(tmp_path):
    proc = maglev("run", "servo", "--controller", "piv", "--duration", "2", "--rate", "500", "--seed", "3",
                  "--ideal-sensor", "--set", "slew_mm_s=4", "--out", str(tmp_path / "o"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    config = metrics["config"]
    assert (config["controller"], config["duration_s"], config["rate_hz"], config["seed"]) == ("piv", 2.0, 500.0, 3)
    assert config["ideal_sensor"] is True and config["slew_mm_s"] == 4.0
    assert "max_transient_error_mm" in proc.stdout and "status" in proc.stdout


def test_python_m_maglev_runs_a_scenario(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "maglev", "run", "imc-unstable", "--out", str(tmp_path / "i"),
                           "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "i" / "metrics.json").read_text())["status"] != "ok"


@pytest.mark.parametrize(
    "args, field",
    [
        (["--set", "colour=red"], "colour"),
        (["--set", "lambda=abc"], "lambda_s"),
        (["--set", "noise_std_mm=-1"], "noise_std_mm"),
        (["--set", "reference=square"], "reference"),
        (["--set", "nokey"], "key=value"),
        (["--rate", "300"], "rate_hz"),
        (["--delay-ms", "2.5"], "delay_ms"),
        (["--lambda", "0"], "lambda"),
        (["--controller", "nosuch"], "controller"),
        (["--duration", "-1"], "duration"),
        (["--duration", "1e6"], "duration_s"),
    ],
)
def test_bad_input_is_rejected_naming_the_field(tmp_path, args, field):
    proc = maglev("run", "servo", *args, "--out", str(tmp_path / "x"), "--quiet")
    assert proc.returncode == 2
    assert field in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()  # nothing half-written


def test_unknown_scenario_is_rejected():
    proc = maglev("run", "nosuch")
    assert proc.returncode == 2 and "scenario" in proc.stderr


def test_existing_output_needs_force_and_strict_reports_a_lost_ball(tmp_path):
    out = tmp_path / "imc"
    assert maglev("run", "imc-unstable", "--out", str(out), "--quiet").returncode == 0  # ran, ball lost: exit 0
    again = maglev("run", "imc-unstable", "--out", str(out), "--quiet")
    assert again.returncode == 2 and "--force" in again.stderr
    strict = maglev("run", "imc-unstable", "--out", str(out), "--force", "--strict", "--quiet")
    assert strict.returncode == 1


def test_quick_report_writes_results_and_figures(tmp_path):
    proc = maglev("report", "--quick", "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "results.md").read_text()
    for section in ("6.1", "6.2", "6.3", "6.4", "| 3 |", "4.1"):
        assert section in text
    assert text.count("reproduced") + text.count("partly") >= 5
    for fig in ("fig6_servo", "fig7_regulatory", "fig8_delay", "fig9_compare", "fig10_cps", "fig_imc_unstable",
                "analysis_bode_eimc", "analysis_sensitivity_eimc", "map_delay_lambda"):
        assert (tmp_path / "figures" / f"{fig}.png").exists()
    results = json.loads((tmp_path / "results.json").read_text())
    assert len(results["claims"]) == 6
    assert results["k2"]["optimum"]["hinf_cost"] <= results["k2"]["rule"]["hinf_cost"]
    # a plant the 24 V rail cannot lift off the post is never "kept"; within the margins
    # (gain reduction margin 0.58: a ±20 % gain change) every liftable one is
    for controller, summary in results["sweep"]["mismatch"]["summary"].items():
        assert summary["kept_unliftable"] == 0
        assert summary["kept"] == summary["liftable"], controller
    again = maglev("report", "--quick", "--out", str(tmp_path), "--quiet")
    assert again.returncode == 2 and "--force" in again.stderr
