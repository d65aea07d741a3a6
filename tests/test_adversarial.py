"""Every input a user can hand the twin ends in a status or one line naming it (exit 2), never a
traceback, a hang or a file outside ``--out``: the reproducers of what once failed, and a seeded
sample of the generator whose long run is ``python -m benchmarks.soak_commands``."""

import re
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from tests.support.adversarial import KINDS, Case, _nested_toml, judge

SHORT = ("--duration", "0.2")


def _module(body: str) -> tuple[tuple[str, bytes], ...]:
    return (("usermod.py", body.encode()),)


HANGING_STEP = (
    "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
    "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m):\n"
    "        while True: pass\n"
)

#: what once ended in a traceback, a hang, a silent acceptance or a stray file, by kind
REPRODUCERS = [
    # files
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.toml"),
        (("s.toml", b"\xff\xfe\x00\x81"),),
    ),
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.toml"),
        (("s.toml", _nested_toml(800)),),
    ),
    Case(
        "settings",
        ("run", "servo", "--quiet", "--out", "{out}", "--config", "s.json"),
        (("s.json", b'{"a": ' * 5000 + b"1" + b"}" * 5000),),
    ),
    Case(
        "recording",
        ("calibrate", "rec.csv", "--quiet", "--out", "{out}"),
        (("rec.csv", "time_s,gap_meas_mm,current_A,voltage_V\n0,8,1,1\n".encode("utf-16")),),
    ),
    Case(
        "recording",
        ("calibrate", "rec.csv", "--quiet", "--out", "{out}"),
        (("rec.csv", b"time_s,gap_meas_mm,current_A,voltage_V\n0," + b"9" * 200_000 + b",1,1\n"),),
    ),
    Case(
        "rundir",
        ("view", "rundir", "--html", "{out}/r.html", "--no-wait"),
        (("rundir", None), ("rundir/trace.csv", b"time_s,gap_m\n0,0.008\n1"), ("rundir/metrics.json", b"[1]")),
    ),
    Case(
        "sweepdir",
        ("sweep", "servo", "--grid", "lambda=0.2,0.3", "--set", "duration_s=0.2", "--workers", "1", "--resume", "sw"),
        (("sw", None), ("sw/plan.json", b""), ("sw/rows", None), ("sw/rows/00000.json", b"{")),
        out="sw",
    ),
    # paths
    Case("path", ("run", "servo", "--quiet", *SHORT, "--out", "afile"), (("afile", b"x"),), out="afile"),
    Case("path", ("run", "servo", "--quiet", *SHORT, "--out", "afile/sub"), (("afile", b"x"),), out="afile/sub"),
    Case("path", ("view", "servo", *SHORT, "--no-wait", "--html", "adir", "--out", "{out}"), (("adir", None),)),
    Case(
        "option",
        (
            "run",
            "regulatory",
            "--quiet",
            "--out",
            "{out}",
            "--duration",
            "0.5",
            "--set",
            "disturbance=force",
            "--set",
            "disturbance_start_s=0",
            "--set",
            "disturbance_force_N=1e308",
        ),
    ),
    # a user's code
    *[
        Case(
            "module", ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"), _module(b)
        )
        for b in ("1 / 0\n", "raise RuntimeError('x')\n", "def f(:\n", "raise KeyError('k')\n", "Thing = 3\n")
    ],
    Case("option", ("config", "--params-of", ":x")),
    Case(
        "module",
        ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"),
        _module("def Thing(params, plant):\n    raise TypeError('factory says no')\n"),
    ),
    Case(
        "module",
        ("run", "servo", "--quiet", *SHORT, "--out", "{out}", "--controller", "usermod:Thing"),
        _module(HANGING_STEP),
    ),
    *[
        Case("module", ("analyze", "--out", "{out}", "--controller", "usermod:Thing", "--json"), _module(body))
        for body in (
            "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m): return 1.0\n"
            "    def linear_system(self): raise RuntimeError('no linear form')\n",
            "import control\nclass Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n    def step(self, t_s, ref_m, gap_m): return 1.0\n"
            "    def linear_system(self): return control.tf([1], [1, 1])\n",
            "class Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
            "    def reset(self, initial_gap_m=None): pass\n"
            "    def step(self, t_s, ref_m, gap_m): raise KeyError('k')\n",
        )
    ],
    Case(
        "module",
        ("analyze", "--out", "{out}", "--controller", "usermod:Thing", "--set", "controller_time_limit_s=0.2"),
        _module(HANGING_STEP),
    ),
    Case("option", ("run", "step", "--quiet", "--out", "{out}", *SHORT, "--set", "controller_time_limit_s=1e308")),
    # paths on file systems that take no files
    *[Case("path", ("run", "servo", "--quiet", *SHORT, "--out", out), out=out) for out in ("/proc/x", "/sys/x")],
    # numbers
    *[Case("option", ("design", "eimc", "--rate", rate)) for rate in ("0", "nan", "abc")],
    Case("option", ("design", "lqr", "--rate", "10")),
    Case("option", ("linearize", "--chain", "--rate", "0.001")),
    Case("option", ("run", "current-step", "--quiet", "--out", "{out}", "--rate", "1e-6")),
    Case("option", ("run", "servo", "--quiet", "--out", "{out}", *SHORT, "--set", "controller_time_limit_s=1e-9")),
    *[
        Case("option", ("run", "servo", "--quiet", "--out", "{out}", "--duration", d))
        for d in ("0.001", "0.01", "0.05")
    ],
    Case("option", ("analyze", "--out", "{out}", "--lambda", "1e-300")),
    # sizes
    Case("size", ("sweep", "servo", "--monte-carlo", "1000000", "--vary", "mass_kg=±5%", "--out", "{out}")),
]


@pytest.mark.parametrize("case", REPRODUCERS, ids=[c.describe()[:90] for c in REPRODUCERS])
def test_a_reproducer_ends_in_a_status_or_one_line(case, tmp_path):
    outcome = judge(case, tmp_path, limit_s=60.0)
    assert outcome.kind in ("ok", "refused"), f"{outcome.kind} (exit {outcome.code}): {outcome.stderr}"
    assert not outcome.strays


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_seeded_sample_of_each_kind_ends_in_a_status_or_one_line(kind, tmp_path_factory):
    seen: list[str] = []

    @settings(
        max_examples=6,
        derandomize=True,
        database=None,
        deadline=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def check(data):
        case = data.draw(KINDS[kind])
        outcome = judge(case, tmp_path_factory.mktemp(kind), limit_s=60.0)
        seen.append(outcome.kind)
        assert outcome.kind in ("ok", "refused"), f"{case.describe()}: {outcome.kind}: {outcome.stderr[-600:]}"

    check()
    assert seen


# ---- the output policy: never a merge, never a stray, one line -------------------------------------
def _claim(path, **kwargs):
    from maglev.outputs import OutputDir

    return OutputDir.claim("run", path, **kwargs)


def test_two_commands_given_the_same_out_never_merge(tmp_path):
    from maglev.cli import shown
    from maglev.sim.errors import ConfigError

    out = tmp_path / "same"
    first, second = _claim(out), _claim(out)  # both checked while it was empty, as two commands at once
    with first as staging:
        (staging / "trace.csv").write_text("servo")
    with pytest.raises(ConfigError) as refused, second as staging:
        (staging / "metrics.json").write_text("regulatory")
    assert sorted(p.name for p in out.iterdir()) == ["trace.csv"]  # the first's whole output, nothing of the second
    assert [p.name for p in tmp_path.iterdir()] == ["same"]  # no staging directory left
    line = shown(refused.value, "run")
    assert line.startswith(f"--out {str(out)!r}: another command wrote there") and "\n" not in line


def test_two_default_directories_of_one_second_give_way_to_each_other(tmp_path, monkeypatch):
    from maglev import outputs

    monkeypatch.chdir(tmp_path)
    first, second = outputs.OutputDir.claim("run", scenario="servo"), outputs.OutputDir.claim("run", scenario="servo")
    assert first.path == second.path  # the same second's name, chosen before either wrote
    for output, name in ((first, "a"), (second, "b")):
        with output as staging:
            (staging / name).write_text(name)
    assert first.path != second.path and (first.path / "a").exists() and (second.path / "b").exists()


def test_a_staging_name_is_short_whatever_the_target_is_called(tmp_path):
    out = tmp_path / ("o" * 250)  # a valid name, within NAME_MAX (255)
    with _claim(out) as staging:
        assert len(staging.name) < 40
        (staging / "f").write_text("1")
    assert (out / "f").read_text() == "1"


def test_a_symlinked_out_is_followed_to_a_directory_or_refused_in_one_line(tmp_path):
    from maglev.cli import shown
    from maglev.sim.errors import ConfigError

    target = tmp_path / "real"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    with _claim(tmp_path / "link") as staging:
        (staging / "f").write_text("1")
    assert (target / "f").read_text() == "1" and (tmp_path / "link").is_symlink()
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    for bad in ("dangling", "loop"):
        with pytest.raises(ConfigError) as refused:
            _claim(tmp_path / bad)  # before any work
        assert "leads nowhere" in shown(refused.value, "run") and "\n" not in str(refused.value)
    assert not (tmp_path / "nowhere").exists()


def test_a_full_file_system_is_one_line_and_leaves_nothing(tmp_path):
    import errno

    from maglev.outputs import write_text_atomic
    from maglev.sim.errors import ConfigError

    out = tmp_path / "o"
    with pytest.raises(ConfigError, match="file system is full.*nothing was written"), _claim(out) as staging:
        write_text_atomic(staging / "trace.csv", "1")
        raise OSError(errno.ENOSPC, "No space left on device")  # as the next write would
    assert list(tmp_path.iterdir()) == []


def test_a_staging_directory_removed_mid_run_is_one_line_and_leaves_nothing(tmp_path):
    import shutil

    from maglev.outputs import write_text_atomic
    from maglev.sim.errors import ConfigError

    out = tmp_path / "o"
    with pytest.raises(ConfigError, match="staging directory was removed"), _claim(out) as staging:
        write_text_atomic(staging / "trace.csv", "1")
        shutil.rmtree(staging)  # another hand (a cleaner of hidden directories)
        write_text_atomic(staging / "metrics.json", "{}")  # recreates it, with a part of the output
    assert list(tmp_path.iterdir()) == []


def test_a_scenario_name_is_slugged_before_it_becomes_a_path(tmp_path, monkeypatch):
    import dataclasses

    from maglev.scenarios import registry

    stray = dataclasses.replace(registry.get("servo"), name="../../x")
    monkeypatch.setitem(registry._LOCAL, "../../x", stray)  # as maglev.register_scenario(stray) does
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    from maglev.api import run_scenario_to

    _, path = run_scenario_to("../../x", {"duration_s": 0.05}, None, progress=False)
    assert path.resolve().is_relative_to(work / "runs" / "run") and path.parent.name == "x"
    assert sorted(p.name for p in tmp_path.rglob("*") if not p.is_relative_to(work)) == ["a"]


# ---- the API checks what the command checks ---------------------------------------------------------
@pytest.mark.parametrize(
    "keywords, says",
    [
        ({"monte_carlo": 1_000_000, "vary": {"km": 10}}, "monte_carlo=1000000: 1000000 points, more than"),
        ({"grid": {"delay_ms": list(range(101)), "seed": list(range(100))}}, "grid: 101 × 100 = 10100 points"),
        ({"monte_carlo": 0, "vary": {"km": 10}}, "monte_carlo=0: "),
        ({"monte_carlo": True, "vary": {"km": 10}}, "monte_carlo=True: "),
        ({"monte_carlo": 5}, "monte_carlo=5: needs at least one vary setting"),
        ({"vary": {"km": 10}}, "vary={'km': 10.0}: needs monte_carlo N"),
        ({"vary": {"km": 150}, "monte_carlo": 2}, "vary['km']=150.0: the spread must be in (0, 100) %"),
        ({"grid": {"seed": [1]}, "sweep_seed": -1}, "sweep_seed=-1: "),
        ({"grid": {"seed": [1]}, "batch": 0}, "batch=0: must be auto or a whole number"),
        ({"grid": {"seed": [1]}, "workers": "many"}, "workers='many': "),
        ({"grid": "seed=1,2"}, "grid='seed=1,2': must be a mapping"),
        ({"grid": {"seed": 7}}, "grid={'seed': 7}: each setting's values must be a list"),
    ],
)
def test_the_apis_sweep_is_checked_as_the_command_is_before_anything_runs(keywords, says, monkeypatch):
    import maglev
    from maglev.sim.errors import ConfigError
    from maglev.sweep import command

    monkeypatch.setattr(command, "_run", lambda *a: pytest.fail("a sweep ran"))  # nothing may run
    with pytest.raises(ConfigError) as refused:
        maglev.sweep_scenario("servo", **keywords)
    assert str(refused.value).startswith(says), str(refused.value)
    assert "--" not in str(refused.value)  # the API's names, not the command line's


def test_the_commands_sweep_names_the_same_errors_by_its_options(tmp_path):
    from tests.support.cli import in_process

    million = in_process("sweep", "servo", "--monte-carlo", "1000000", "--vary", "km=±10%", cwd=tmp_path)
    grid = ",".join(map(str, range(101)))
    big = in_process("sweep", "servo", "--grid", f"delay_ms={grid}", "--grid", f"seed={grid[:-4]}", cwd=tmp_path)
    seed = in_process("sweep", "servo", "--grid", "seed=1", "--sweep-seed", "-1", cwd=tmp_path)
    assert million.stderr.startswith("maglev sweep: error: --monte-carlo 1000000: 1000000 points, more than")
    assert big.stderr.startswith("maglev sweep: error: --grid: 101 × 100 = 10100 points")
    assert seed.stderr.startswith("maglev sweep: error: --sweep-seed '-1': ")
    assert {p.returncode for p in (million, big, seed)} == {2} and list(tmp_path.iterdir()) == []


def test_a_resume_whose_points_is_a_file_is_one_line(tmp_path):
    from tests.support.cli import in_process

    args = ("sweep", "servo", "--grid", "seed=1", "--set", "duration_s=0.05", "--workers", "1", "--quiet")
    first = in_process(*args, "--out", "sw", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    import shutil

    shutil.rmtree(tmp_path / "sw" / "points")
    (tmp_path / "sw" / "points").write_text("")
    again = in_process(*args, "--resume", "sw", cwd=tmp_path)
    assert again.returncode == 2 and "points is a file" in again.stderr and "Traceback" not in again.stderr


# ---- a damaged run directory handed to view, and view's --png ---------------------------------------
TRACE_HEADER = (
    "time_s,ref_mm,gap_mm,gap_meas_mm,error_mm,velocity_mm_s,current_A,current_meas_A,current_cmd_A,voltage_V"
)


@pytest.mark.parametrize(
    "metrics, trace, says",
    [
        ('{"config": {}, "t_end_s": 1}', TRACE_HEADER + "\n" + ",".join("0" * 10), "status None"),
        ('{"status": "ok", "t_end_s": 1}', TRACE_HEADER + "\n" + ",".join("0" * 10), "'config' table"),
        ("[1, 2]", TRACE_HEADER + "\n" + ",".join("0" * 10), "'config' table"),
        ('{"config": [], "status": "ok", "t_end_s": 1}', TRACE_HEADER, "'config' table"),
        ('{"config": {}, "status": "ok", "t_end_s": 1}', "", "trace.csv"),
        ('{"config": {}, "status": "ok", "t_end_s": 1}', "time_s\n0\n", "lacks the column"),
        ('{"config": {}, "status": "ok", "t_end_s": 1}', TRACE_HEADER + "\n", "has no rows"),
    ],
)
def test_a_damaged_run_directory_is_one_line(tmp_path, metrics, trace, says):
    from maglev.outputs import load_run
    from maglev.sim.errors import ConfigError

    (tmp_path / "metrics.json").write_text(metrics)
    (tmp_path / "trace.csv").write_text(trace)
    with pytest.raises(ConfigError, match=says) as refused:
        load_run(tmp_path)
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize("png", ["afile/frames", "/proc/frames"])
def test_view_png_where_no_directory_can_be_is_one_line_before_any_run(tmp_path, png):
    from tests.support.cli import in_process

    (tmp_path / "afile").write_text("x")
    done = in_process("view", "servo", "--duration", "0.05", "--png", png, "--no-wait", "--quiet", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.startswith(f"maglev view: error: --png {png!r}"), done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# ---- what a user's factory is handed, and what a factory may be -------------------------------------
def test_a_factory_cannot_change_what_later_designs_are_handed():
    import numpy as np

    import maglev
    from maglev.sim.build import design_plant

    plant = design_plant(1000.0)
    before = {n: np.array(a) for n, a in (("A", plant.linearization(9e-3).A), ("chain", plant.chain(9e-3).A))}
    lqr_alone = maglev.run("servo", controller="lqr", duration_s=0.3).metrics

    def edits(params, design):
        design.linearization(9e-3).A[1, 0] *= 3  # in place, on the object every design shares
        raise AssertionError("not reached: the design inputs are read-only")

    with pytest.raises(maglev.ConfigError, match="its factory failed.*read-only"):
        maglev.run("servo", controller=edits, duration_s=0.3)
    with pytest.raises(ValueError, match="read-only"):
        plant.chain(9e-3).A[0, 0] = 0.0
    assert np.array_equal(plant.linearization(9e-3).A, before["A"]) and np.array_equal(
        plant.chain(9e-3).A, before["chain"]
    )
    assert maglev.run("servo", controller="lqr", duration_s=0.3).metrics == lqr_alone  # LQR designs as alone


def test_any_callable_factory_is_taken():
    import functools

    import maglev
    from tests.controllers_for_tests import FullCurrent

    class Factory:
        def __call__(self, params, plant):
            return FullCurrent(params, plant)

    for factory in (functools.partial(FullCurrent), Factory()):
        result = maglev.run("servo", controller=factory, duration_s=0.05)
        assert result.trace["current_cmd_A"][0] == 3.0  # the factory's controller stepped


@pytest.mark.parametrize("attr", ["math:hypot", "builtins:print", "os:getcwd", "collections:OrderedDict"])
def test_module_attr_naming_a_callable_that_is_not_a_factory_is_one_line(tmp_path, attr):
    from tests.support.cli import in_process

    done = in_process("run", "servo", "--quiet", "--duration", "0.05", "--controller", attr, "--out", "o", cwd=tmp_path)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert f"'{attr}'" in done.stderr and "Traceback" not in done.stderr and not (tmp_path / "o").exists()


# ---- what a user's scenario hands back, and settings files -------------------------------------------
@pytest.mark.parametrize("value, written", [(float("nan"), None), (None, None), (float("inf"), None), (2.5, 2.5)])
def test_a_user_scenarios_metric_that_is_no_number_is_written_as_null(tmp_path, value, written, monkeypatch):
    import dataclasses
    import json

    import maglev
    from maglev.scenarios import registry

    monkeypatch.setattr(registry, "_LOCAL", dict(registry._LOCAL))
    odd = dataclasses.replace(registry.get("servo"), name="odd", metrics=lambda result: {"score": value})
    result = maglev.run(maglev.register_scenario(odd), duration_s=0.05, out_dir=tmp_path / "o")
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["metrics"]["score"] == written
    assert result.runs[0].ok and "score" in result.metrics


def test_a_user_scenarios_complex_metric_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    import dataclasses

    import maglev
    from maglev.scenarios import registry

    monkeypatch.setattr(registry, "_LOCAL", dict(registry._LOCAL))
    odd = dataclasses.replace(registry.get("servo"), name="complex", metrics=lambda result: {"score": 1 + 2j})
    maglev.register_scenario(odd)
    with pytest.raises(maglev.ConfigError, match=r"\['metrics'\]\['score'\] = \(1\+2j\) is a complex number"):
        maglev.run("complex", duration_s=0.05, out_dir=tmp_path / "o")
    assert list(tmp_path.iterdir()) == []


def test_a_json_settings_file_with_a_key_twice_is_refused(tmp_path):
    from tests.support.cli import in_process

    (tmp_path / "s.json").write_text('{"duration_s": 0.1, "duration_s": 0.2}')
    done = in_process("run", "servo", "--quiet", "--config", "s.json", "--out", "o", cwd=tmp_path)
    assert done.returncode == 2 and "'duration_s' is given twice" in done.stderr and not (tmp_path / "o").exists()


def test_a_settings_file_value_an_option_overrides_is_still_checked(tmp_path):
    from tests.support.cli import in_process

    (tmp_path / "s.toml").write_text('duration_s = "long"\n')
    done = in_process("run", "servo", "--quiet", "--config", "s.toml", "--duration", "0.1", "--out", "o", cwd=tmp_path)
    assert done.returncode == 2 and "--config 's.toml': duration_s = 'long'" in done.stderr


def test_a_noise_wider_than_the_sensors_reach_is_refused():
    import maglev

    with pytest.raises(maglev.ConfigError, match=r"noise_std_mm = 1e\+308: must be ≤ 14 mm"):
        maglev.RunConfig().with_overrides({"noise_std_mm": "1e308"})


# ---- analyze on what a user's controller hands back ------------------------------------------------
USER_CONTROLLER = (
    "import control\nclass Thing:\n    def __init__(self, params, plant): self.dt = plant.dt\n"
    "    def reset(self, initial_gap_m=None): pass\n"
)


@pytest.mark.parametrize(
    "body, says",
    [
        ("    def step(self, t_s, ref_m, gap_m): return '1.0'\n", "returned str '1.0', not a real number"),
        ("    def step(self, t_s, ref_m, gap_m): return 1j\n", "returned complex 1j, not a real number"),
        ("    def step(self, t_s, ref_m, gap_m): return True\n", "returned bool True, not a real number"),
        ("    def step(self, t_s, ref_m, gap_m): return float('inf')\n", "returned inf, not a finite current command"),
        (
            "    def step(self, t_s, ref_m, gap_m): return 1.0\n    def linear_system(self): return 'a system'\n",
            "linear_system() must return a python-control system, not str",
        ),
        (
            "    def step(self, t_s, ref_m, gap_m): return 1.0\n    def linear_system(self):\n"
            "        return control.ss([[float('nan')]], [[1, 1]], [[1]], [[0, 0]], self.dt)\n",
            "linear_system() has matrices that are not finite",
        ),
        (
            "    def step(self, t_s, ref_m, gap_m): return 1.0\n    def linear_system(self):\n"
            "        return control.tf([1], [1, 2]) * 'x'\n",
            "its linear_system() failed (TypeError",
        ),
    ],
    ids=["str", "complex", "bool", "inf", "not-a-system", "nan-matrix", "raises-in-control"],
)
def test_analyze_on_what_a_users_controller_hands_back_is_one_line(tmp_path, body, says):
    from tests.support.cli import in_process

    (tmp_path / "usermod.py").write_text(USER_CONTROLLER + body)
    done = in_process("analyze", "--controller", "usermod:Thing", "--out", "o", cwd=tmp_path)
    assert done.returncode == 2 and says in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


# ---- the Python API's arguments of the wrong type --------------------------------------------------
@pytest.mark.parametrize(
    "call, says",
    [
        (lambda m: m.run("servo", against=5), "against=5: must be a list"),
        (lambda m: m.run("servo", out_dir=5, duration_s=0.01), "out_dir=5: must be a path"),
        (lambda m: m.run("servo", controller_params=5), "controller_params=5: must be a mapping"),
        (lambda m: m.run(123), "scenario=123: must be text"),
        (lambda m: m.linearize(chain="yes"), "chain='yes': must be true or false"),
        (lambda m: m.sweep_scenario("servo", grid={5: [1]}), "grid=5: its keys must be setting names"),
        (lambda m: m.sweep_scenario(5), "scenario=5: must be text"),
        (lambda m: m.calibrate_recording(5), "recording=5: must be a path"),
        (lambda m: m.load_run(5), "run_dir=5: must be a path"),
        (lambda m: m.analyze(gap_mm=[1]), "gap_mm=[1]: must be a number"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_an_api_argument_of_the_wrong_type_is_a_config_error_naming_it(call, says):
    import maglev

    with pytest.raises(maglev.ConfigError) as refused:
        call(maglev)
    assert str(refused.value).startswith(says), str(refused.value)


# ---- the environment's ControllerPolicy on a user's controller that fails --------------------------
class _Fails:
    def __init__(self, params, plant, how="step"):
        self.dt, self.how = plant.dt, how

    def reset(self, initial_gap_m=None):
        if self.how == "reset":
            raise RuntimeError("no reset")

    def step(self, t_s, ref_m, gap_m):
        return {
            "step": lambda: 1 / 0,
            "text": lambda: "1.0",
            "nan": lambda: float("nan"),
            "base": lambda: (_ for _ in ()).throw(GeneratorExit),
        }[self.how]()


@pytest.mark.parametrize(
    "how, says",
    [
        ("reset", "its reset failed (RuntimeError: no reset"),
        ("step", "its step at t = 0.000 s failed (ZeroDivisionError"),
        ("text", "its step at t = 0.000 s returned str '1.0', not a real number"),
        ("nan", "its step at t = 0.000 s returned nan, not a finite current command [A]"),
        ("base", "its step at t = 0.000 s failed (GeneratorExit"),
    ],
)
def test_the_environments_controller_policy_names_a_failing_controller(how, says):
    import functools

    pytest.importorskip("gymnasium")
    import maglev.gym
    from maglev.gym.policy import ControllerFailed, ControllerPolicy

    env = maglev.gym.make("maglev/LevitationServo-v0", episode_s=0.1)
    policy = ControllerPolicy(env, functools.partial(_Fails, how=how))
    observation, _ = env.reset(seed=0)
    with pytest.raises(ControllerFailed, match=rf"^controller '.*_Fails.*': {re.escape(says)}"):
        policy.reset(observation)
        policy(observation)


def test_reaching_for_a_scheduler_leaves_dasks_own_configuration_whole():
    """In a fresh interpreter (this one imported distributed long ago): the connect timeout is set
    for the attempt only, and distributed's defaults survive it, whether the attempt fails or not
    (dask.config.set's exit deleted the whole "distributed" section when distributed was first
    imported inside it, and every later submit failed with KeyError: 'distributed')."""
    pytest.importorskip("distributed")
    code = (
        "import dask\n"
        "from maglev.sweep import command\n"
        "from maglev.sweep.plan import SweepRequest\n"
        "request = SweepRequest.of(scenario='servo', grid={'seed': [1]}, dask='foo://x')\n"
        "try:\n"
        "    command._executor(request)\n"
        "except Exception as error:\n"
        "    print(type(error).__name__)\n"
        "print(dask.config.get('distributed.admin.large-graph-warning-threshold'))\n"
        "print(dask.config.get('distributed.comm.timeouts.connect'))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    refused, threshold, timeout = done.stdout.split()
    assert refused == "FieldError" and threshold and timeout == "30s"  # dask's default again


@pytest.mark.parametrize(
    "address, says",
    [
        ("not an address::", "invalid address"),
        ("foo://x", "unknown address scheme"),
        pytest.param("tcp://127.0.0.1:1", "Timed out", marks=pytest.mark.slow),
    ],
)
def test_sweep_on_a_dask_address_that_leads_nowhere_is_one_line(tmp_path, address, says, monkeypatch):
    pytest.importorskip("distributed")
    from maglev.sweep import command
    from tests.support.cli import in_process

    monkeypatch.setattr(command, "DASK_CONNECT_S", 2)
    args = ("sweep", "servo", "--grid", "seed=1", "--set", "duration_s=0.05", "--quiet", "--dask", address)
    done = in_process(*args, "--out", "o", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.startswith(f"maglev sweep: error: --dask {address!r}: "), done.stderr
    assert says in done.stderr and len(done.stderr.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []
