"""``maglev view``'s request (``maglev.view.ViewRequest``): the command line and a Python caller
of ``maglev.view.view_command`` refuse the same bad value with the same words, each naming the
field its own way (``--html``, ``html=``), before anything is simulated or written."""

from __future__ import annotations

import json

import pytest

from maglev.sim.errors import ConfigError
from maglev.view import ViewRequest, view_command


def _a_file(tmp_path):
    (tmp_path / "afile").write_text("x")
    return "afile"


def _earlier_frames(tmp_path):
    """A directory of frames an earlier ``--png`` left (a shorter render would leave them beside its own)."""
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "frame_0019.png").write_bytes(b"\x89PNG")
    return "frames"


def _two_runs(tmp_path):
    """The directory ``maglev run --against`` writes: one directory per run, the comparison beside."""
    for slug in ("piv", "eimc"):
        (tmp_path / "both" / slug).mkdir(parents=True)
        (tmp_path / "both" / slug / "trace.csv").write_text("time_s\n0\n")
    (tmp_path / "both" / "metrics.json").write_text(json.dumps({"runs": []}))
    return "both"


def _a_run(tmp_path):
    """A run directory (what is in its files is read only after the options are checked)."""
    (tmp_path / "arun").mkdir()
    (tmp_path / "arun" / "trace.csv").write_text("time_s\n0\n")
    (tmp_path / "arun" / "metrics.json").write_text("{}")
    return "arun"


#: A bad value as each front end is given it: the command line's arguments (after the scenario,
#: which is the case's own when it names one) and the request's keywords; the field as the
#: command line and as Python name it (None: an error of no one field, the same in both); and
#: what both say.  Each is refused before the scenario runs: its output would be there.
REFUSALS = {
    "html under a file": (
        lambda t: ["servo", "--html", f"{_a_file(t)}/r.html"],
        lambda t: {"scenario": "servo", "html": "afile/r.html"},
        "--html 'afile/r.html'",
        "html='afile/r.html'",
        "'afile' is a file, not a directory",
    ),
    "html a directory": (
        lambda t: ["servo", "--html", "."],
        lambda t: {"scenario": "servo", "html": "."},
        "--html '.'",
        "html='.'",
        "is a directory: name a file in it",
    ),
    "html in a missing directory": (
        lambda t: ["servo", "--html", "nowhere/r.html"],
        lambda t: {"scenario": "servo", "html": "nowhere/r.html"},
        "--html 'nowhere/r.html'",
        "html='nowhere/r.html'",
        "its directory 'nowhere' does not exist",
    ),
    "html where nothing can be written": (
        lambda t: ["servo", "--html", "/proc/r.html"],
        lambda t: {"scenario": "servo", "html": "/proc/r.html"},
        "--html '/proc/r.html'",
        "html='/proc/r.html'",
        "cannot write in '/proc'",
    ),
    "png under a file": (
        lambda t: ["servo", "--png", f"{_a_file(t)}/frames"],
        lambda t: {"scenario": "servo", "png": "afile/frames"},
        "--png 'afile/frames'",
        "png='afile/frames'",
        "'afile' is a file, not a directory",
    ),
    "out under a file": (
        lambda t: ["servo", "--out", f"{_a_file(t)}/run"],
        lambda t: {"scenario": "servo", "out_dir": "afile/run"},
        "--out 'afile/run'",
        "out_dir='afile/run'",
        "'afile' is a file, not a directory",
    ),
    "a host that is no address": (
        lambda t: ["servo", "--host", "no such host.invalid"],
        lambda t: {"scenario": "servo", "host": "no such host.invalid"},
        "--host 'no such host.invalid'",
        "host='no such host.invalid'",
        "not an address this machine can resolve",
    ),
    "a directory of two runs": (
        lambda t: [_two_runs(t)],
        lambda t: {"scenario": "both"},
        None,
        None,
        "holds 2 runs, not one: view one of both/eimc, both/piv",
    ),
    "a directory that is no run": (
        lambda t: [(t / "empty").mkdir() or "empty"],
        lambda t: {"scenario": "empty"},
        None,
        None,
        "'empty' is a directory but not a run (no trace.csv)",
    ),
    "live on a replay": (
        lambda t: [_a_run(t), "--live"],
        lambda t: {"scenario": "arun", "live": True},
        "--live",
        "live",
        "simulates a scenario; a run directory is replayed as it was recorded",
    ),
    "out on a replay": (
        lambda t: [_a_run(t), "--out", "o"],
        lambda t: {"scenario": "arun", "out_dir": "o"},
        "--out 'o'",
        "out_dir='o'",
        "a run directory is replayed, not run again",
    ),
    "run settings on a replay": (
        lambda t: [_a_run(t), "--duration", "5", "--force"],
        lambda t: {"scenario": "arun", "settings": {"duration_s": "5", "force": True}, "force": True},
        None,
        None,
        "the run settings duration_s choose a scenario's new run",
    ),
    "an unknown scenario": (
        lambda t: ["nosuch"],
        lambda t: {"scenario": "nosuch"},
        None,
        None,
        "scenario = 'nosuch': must be one of servo, regulatory",
    ),
    "png into frames of an earlier render": (
        lambda t: ["servo", "--png", _earlier_frames(t)],
        lambda t: {"scenario": "servo", "png": "frames"},
        "--png 'frames'",
        "png='frames'",
        "exists and is not empty: choose another, or pass",
    ),
    "html over an existing file": (
        lambda t: ["servo", "--html", _a_file(t)],
        lambda t: {"scenario": "servo", "html": "afile"},
        "--html 'afile'",
        "html='afile'",
        "exists: choose another name, or pass",
    ),
    "an empty png directory": (
        lambda t: ["servo", "--png", ""],
        lambda t: {"scenario": "servo", "png": ""},
        "--png ''",
        "png=''",
        "must name a file or directory (it is empty)",
    ),
    "an empty html file": (
        lambda t: ["servo", "--html", ""],
        lambda t: {"scenario": "servo", "html": ""},
        "--html ''",
        "html=''",
        "must name a file or directory (it is empty)",
    ),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_both_front_ends_refuse_the_same_value_each_naming_the_field_its_own_way(
    case, tmp_path, maglev_cli, monkeypatch
):
    arguments, keywords, option, keyword, says = REFUSALS[case]
    done = maglev_cli.here("view", *arguments(tmp_path), "--no-wait", "--quiet", cwd=tmp_path)
    line = done.stderr
    assert done.returncode == 2 and line.count("\n") == 1 and "Traceback" not in line, line
    assert line.startswith(f"maglev view: error: {option + ': ' if option else ''}") and says in line, line
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as error:
        view_command(ViewRequest.of(wait=False, progress=False, **keywords(tmp_path)))
    message = str(error.value)
    assert message.startswith(f"{keyword}: " if keyword else "") and says in message and "--" not in message, message
    assert not (tmp_path / "runs").exists()  # nothing simulated: a new run's default output is there


@pytest.mark.parametrize(
    "keywords, says",
    [
        ({"html": 3}, "html=3: must be a path (text or a pathlib.Path)"),
        ({"png": b"frames"}, "png=b'frames': must be a path"),
        ({"live": "yes"}, "live='yes': must be true or false"),
        ({"wait": 0}, "wait=0: must be true or false"),
        ({"host": 127}, "host=127: must be text"),
        ({"settings": ["duration_s", 1]}, "settings=['duration_s', 1]: "),
        ({"scenario": None}, "scenario=None: must be text"),
        ({"fps": 10}, "fps: no such option"),
    ],
)
def test_the_request_refuses_what_the_command_line_cannot_give(keywords, says):
    """What only Python can hand over (a number for a path or a host, text for a flag) is
    refused naming the keyword, the value and what is allowed."""
    with pytest.raises(ConfigError) as error:
        ViewRequest.of(**({"scenario": "servo"} | keywords))
    assert str(error.value).startswith(says), str(error.value)


def test_a_good_request_keeps_the_values_as_the_command_line_gives_them(tmp_path):
    """The command line's text and Python's values make the same request."""
    from argparse import Namespace
    from pathlib import Path

    from maglev.commands.view import request

    args = Namespace(
        scenario="servo",
        live=True,
        html="r.html",
        png=None,
        no_wait=True,
        out=str(tmp_path / "o"),
        force=False,
        quiet=True,
        host="localhost",
        duration="0.5",
        set=["noise_std_mm=0"],
    )
    python = ViewRequest.of(
        scenario="servo",
        settings={"duration_s": "0.5", "noise_std_mm": "0"},
        live=True,
        html=Path("r.html"),
        wait=False,
        out_dir=tmp_path / "o",
        progress=False,
        host="localhost",
    )
    assert request(args) == python
