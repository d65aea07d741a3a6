"""``maglev run``, ``list`` and ``report`` from the command line."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.cli import in_process as maglev  # refusals and options: in this process (seconds each faster)


def test_list_shows_scenarios_and_controllers():
    out = maglev("list").stdout
    for name in ("servo", "regulatory", "delay", "compare", "imc-unstable", "eimc", "piv", "imc"):
        assert name in out


def test_run_with_options_writes_outputs_and_prints_a_table(tmp_path):
    proc = maglev(
        "run",
        "servo",
        "--controller",
        "piv",
        "--duration",
        "2",
        "--rate",
        "500",
        "--seed",
        "3",
        "--ideal-sensor",
        "--set",
        "slew_mm_s=4",
        "--out",
        str(tmp_path / "o"),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    config = metrics["config"]
    assert (config["controller"], config["duration_s"], config["rate_hz"], config["seed"]) == ("piv", 2.0, 500.0, 3)
    assert config["ideal_sensor"] is True and config["slew_mm_s"] == 4.0
    assert "max_transient_error_mm" in proc.stdout and "status" in proc.stdout


def test_python_m_maglev_runs_a_scenario(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "maglev",
            "run",
            "imc-unstable",
            "--out",
            str(tmp_path / "i"),
            "--quiet",
            "--duration",
            "1.5",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "i" / "metrics.json").read_text())["status"] != "ok"


@pytest.mark.parametrize(
    "args, field",
    [
        (["--set", "colour=red"], "colour"),
        (["--set", "lambda=abc"], "lambda_s"),
        (["--set", "noise_std_mm=-1"], "noise_std_mm"),
        (["--set", "reference=triangle"], "reference"),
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


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_quick_report_writes_results_and_figures(tmp_path):
    proc = maglev("report", "--quick", "--out", str(tmp_path), "--quiet")
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "results.md").read_text()
    for section in ("6.1", "6.2", "6.3", "6.4", "| 3 |", "4.1"):
        assert section in text
    for fig in (
        "fig6_servo",
        "fig7_regulatory",
        "fig8_delay",
        "fig9_compare",
        "fig10_cps",
        "fig_imc_unstable",
        "analysis_bode_eimc",
        "analysis_sensitivity_eimc",
        "map_delay_lambda",
        "fig_step",
    ):
        assert (tmp_path / "figures" / f"{fig}.png").exists()
    results = json.loads((tmp_path / "results.json").read_text())
    assert len(results["claims"]) == 6
    # each claim's verdict, by section, as the README's findings give their physical reasons: 6.1's
    # 0.004 mm is a third of an ADC count; 30 ms exceeds both delay margins (6.3); PIV's
    # feed-forward wins below 1 Hz (6.4); K2's rule is not eq. (17)'s optimum (4.1); λ = 0.2's
    # peak is within one ADC count of λ = 0.17's, which the rig's sensor cannot tell apart, and
    # its IAE is the larger (6.2); IMC loses the ball while its command stays bounded (3).
    # Compared whole, so "not reproduced" never counts as "reproduced".
    verdicts = {claim["section"]: claim["verdict"] for claim in results["claims"]}
    # 6.2's two peaks lie within one ADC count of each other: which side of that tolerance they
    # fall on moves with the round-off of the finite-difference linearisation the EIMC is designed
    # on, so either verdict below "reproduced" is the twin's answer
    assert verdicts.pop("6.2") in ("partly", "not reproduced")
    assert verdicts == {
        "6.1": "not reproduced",
        "6.3": "not reproduced",
        "6.4": "not reproduced",
        "3": "partly",
        "4.1": "not reproduced",
    }
    assert all(f"**{v}**" in text for v in verdicts.values())
    assert results["k2"]["optimum"]["hinf_cost"] <= results["k2"]["rule"]["hinf_cost"]
    # a plant the 24 V rail cannot lift off the post is never "kept"; within the margins
    # (gain reduction margin 0.58: a ±20 % gain change) every liftable one is
    for controller, summary in results["sweep"]["mismatch"]["summary"].items():
        assert summary["kept_unliftable"] == 0
        assert summary["kept"] == summary["liftable"], controller
    # beyond the paper: LQR and the MPC on every comparison, each with a verdict that follows
    # from the numbers
    table = {row["controller"]: row for row in results["beyond_the_paper"]["table"]}
    assert set(table) == {"eimc", "piv", "lqr", "mpc"}
    verdicts = {v["controller"]: v for v in results["beyond_the_paper"]["verdicts"]}
    assert set(verdicts) == {"lqr", "mpc"}
    for name, verdict in verdicts.items():
        margin = table[name]["delay_margin_ms"]
        if margin < min(table["eimc"]["delay_margin_ms"], table["piv"]["delay_margin_ms"]):
            assert f"delay margin {margin:.3g} ms" in verdict["not_better"], name
    assert "LQR" in text and "MPC" in text and "Beyond the paper" in text
    assert "## Quanser's specifications" in text and len(results["specifications"]["claims"]) == 2
    again = maglev("report", "--quick", "--out", str(tmp_path), "--quiet")
    assert again.returncode == 2 and "--force" in again.stderr
    unknown = maglev("report", "--quick", "--controller", "nosuch", "--out", str(tmp_path / "x"), "--quiet")
    assert unknown.returncode == 2 and "nosuch" in unknown.stderr and not (tmp_path / "x").exists()


def _with_test_controllers(*args):
    """The command with this folder importable (``controllers_for_tests``), in this process."""
    here = str(Path(__file__).parent)
    sys.path.insert(0, here)
    try:
        return maglev(*args)
    finally:
        sys.path.remove(here)


def test_a_user_error_is_one_line_and_a_bug_keeps_its_traceback(tmp_path, monkeypatch):
    rejected = _with_test_controllers(
        "run",
        "servo",
        "--controller",
        "controllers_for_tests:rejecting_factory",
        "--out",
        str(tmp_path / "a"),
        "--quiet",
    )
    assert rejected.returncode == 2 and "Traceback" not in rejected.stderr
    assert "cannot design with these settings" in rejected.stderr and len(rejected.stderr.strip().splitlines()) == 1
    # a user's factory failing in the user's own code is their input: one line naming where, and
    # its traceback behind --debug
    theirs = ("run", "servo", "--controller", "controllers_for_tests:buggy_factory", "--quiet")
    failed = _with_test_controllers(*theirs, "--out", str(tmp_path / "b"))
    assert failed.returncode == 2 and "Traceback" not in failed.stderr
    assert "KeyError" in failed.stderr and "controllers_for_tests.py:" in failed.stderr
    assert len(failed.stderr.strip().splitlines()) == 1
    debug = _with_test_controllers(*theirs, "--out", str(tmp_path / "c"), "--debug")
    assert debug.returncode == 2 and "Traceback" in debug.stderr and 'return {}["missing"]' in debug.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
    # a bug of ours (an exception raised inside maglev) keeps its traceback: main() does not catch it
    from maglev import api, cli

    def broken(*args, **kwargs):
        return {}["ours"]

    monkeypatch.setattr(api, "run_scenario", broken)
    with pytest.raises(KeyError, match="ours"):
        cli.main(["run", "servo", "--out", str(tmp_path / "d"), "--quiet", "--duration", "0.1"])
    assert not (tmp_path / "d").exists()


def test_maglev_run_designs_each_controller_once(tmp_path, monkeypatch):
    import controllers_for_tests

    from maglev.cli import main

    controllers_for_tests.CALLS.clear()
    code = main(
        [
            "run",
            "compare",
            "--duration",
            "0.3",
            "--set",
            "controller=controllers_for_tests:counting_piv",
            "--out",
            str(tmp_path / "c"),
            "--quiet",
        ]
    )
    assert code == 0 and controllers_for_tests.CALLS == [1e-3]  # the variants collapse to one run, one design


def test_the_settings_schema_declares_units_ranges_and_choices():
    schema = json.loads(maglev("config", "--schema").stdout)
    fields = schema["properties"]
    assert fields["delay_ms"]["maximum"] == 100 and fields["delay_ms"]["minimum"] == 0
    assert set(fields["reference"]["enum"]) == {"servo", "setpoint", "square"}
    assert all("description" in f for f in fields.values())
    assert "[ms]" in fields["delay_ms"]["description"] and "[Hz]" in fields["rate_hz"]["description"]
    params = json.loads(maglev("config", "--params-of", "eimc").stdout)["properties"]
    assert params["lambda_s"]["minimum"] == 1e-4 and "[s]" in params["lambda_s"]["description"]


def test_every_command_has_a_help_that_exits_0():
    from maglev.cli import build_parser

    commands = [name for action in build_parser()._subparsers._group_actions for name in action.choices]
    assert {"run", "sweep", "view", "analyze", "report", "calibrate"} <= set(commands)
    for command in [[], *([c] for c in commands)]:
        proc = maglev(*command, "--help")
        assert proc.returncode == 0 and "usage:" in proc.stdout, (command, proc.stderr)


def test_report_defaults_to_a_fresh_directory_under_runs(tmp_path, monkeypatch):
    """``maglev report`` without --out writes into runs/report/<UTC time>/ like every command,
    all or nothing (the report itself is replaced by one file: the output policy is tested)."""
    import maglev.report
    from maglev.cli import main

    def build_report(out_dir, **_):
        (Path(out_dir) / "results.md").write_text("a report\n")
        return Path(out_dir) / "results.md"

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(maglev.report, "build_report", build_report)
    assert main(["report", "--quiet"]) == 0
    (made,) = [p for p in (tmp_path / "runs" / "report").iterdir() if p.name != "latest"]
    assert (made / "results.md").read_text() == "a report\n"
    assert (tmp_path / "runs" / "report" / "latest").resolve() == made.resolve()

    def failing(out_dir, **_):
        (Path(out_dir) / "results.md").write_text("half")
        raise KeyboardInterrupt

    monkeypatch.setattr(maglev.report, "build_report", failing)
    assert main(["report", "--quiet", "--out", "r"]) == 130 and not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    "keywords, python_says, option, says",
    [
        ({"controllers": "lqr"}, "controllers='lqr': must be a list", None, None),
        ({"controllers": ["lqr", "no-such-law"]}, "no-such-law", ["--controller", "no-such-law"], "no-such-law"),
        ({"quick_mode": "yes"}, "quick='yes'", None, None),
    ],
)
def test_report_checks_its_arguments_once_before_it_claims_a_directory(
    keywords, python_says, option, says, tmp_path, monkeypatch, capsys
):
    """``write_report``'s arguments are a ReportRequest: a bad one is a ConfigError naming it in
    Python, one line (exit 2) on the command line, and no directory is made."""
    import maglev.report
    from maglev.cli import main
    from maglev.sim.errors import ConfigError

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(maglev.report, "build_report", lambda *a, **k: pytest.fail("the report ran"))
    with pytest.raises(ConfigError, match=re.escape(python_says)):
        maglev.report.write_report(tmp_path / "r", **keywords)
    if option is not None:
        assert main(["report", "--quiet", "--out", "r2", *option]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists() and not (tmp_path / "r2").exists() and not (tmp_path / "runs").exists()


def test_the_same_command_twice_keeps_both_runs(tmp_path):
    """Without --out each run gets a fresh directory runs/<command>/<scenario>/<UTC time>/
    (ignored by git), as the README says, and its latest points at the newest."""
    for _ in range(2):
        proc = maglev("run", "servo", "--duration", "0.2", "--quiet", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    runs = sorted(p for p in (tmp_path / "runs" / "run" / "servo").iterdir() if p.name != "latest")
    assert len(runs) == 2 and all((p / "metrics.json").exists() for p in runs)
    assert (tmp_path / "runs" / "run" / "servo" / "latest").resolve() == runs[-1].resolve()
    assert "runs/<command>/<scenario>/<UTC time>/" in (Path(__file__).parent.parent / "README.md").read_text()
    assert "/runs/" in (Path(__file__).parent.parent / ".gitignore").read_text().splitlines()
