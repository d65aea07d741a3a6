"""Every option's text is checked as the run configuration checks it: bad input exits 2 with one
line naming the option, the value and what is allowed; ``--debug`` adds the traceback."""

import subprocess
import sys

import pytest

from tests.support.cli import in_process as maglev  # refusals and options: in this process (seconds each faster)


def one_line_error(proc, *names):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    for name in names:
        assert name in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    "args, names",
    [
        (["design", "eimc", "--rate", "abc"], ["--rate", "'abc'", "must be a number"]),
        (["design", "eimc", "--rate", "0"], ["--rate", "'0'", "must be > 0"]),
        (["design", "eimc", "--rate", "nan"], ["--rate", "'nan'"]),
        (["design", "lqr", "--rate", "10"], ["--rate", "10", "must be ≥"]),
        (["design", "eimc", "--rate", "300"], ["--rate", "1000/n"]),
        (["linearize", "--chain", "--rate", "0.001"], ["--rate", "0.001", "must be ≥"]),
        (["linearize", "--gap-mm", "-1"], ["--gap-mm", "'-1'"]),
        (["config", "--params-of", ":x"], ["controller", "':x'", "module:attr"]),
        (["sweep", "servo", "--grid", "lambda=0.1", "--sweep-seed", "-1"], ["--sweep-seed", "'-1'", "≥ 0"]),
        (["sweep", "servo", "--grid", "lambda=0.1", "--workers", "0"], ["--workers", "'0'", "≥ 1"]),
        (["serve", "servo", "--timeout", "1e308"], ["--timeout", "≤ 86400"]),
        (["client", "--port", "70000"], ["--port", "≤ 65535"]),
        (["client", "--port", "0"], ["--port", "'0'", "≥ 1"]),
        (["serve", "servo", "--port", "http"], ["--port", "'http'", "whole number"]),
        (["serve", "servo", "--deadline-ms", "0"], ["--deadline-ms", "'0'", "> 0"]),
        (["client", "--timeout", "nan"], ["--timeout", "'nan'"]),
        (["run", "current-step", "--controller", "piv"], ["controller", "'piv'", "current-step", "open"]),
    ],
)
def test_bad_option_text_is_one_line_naming_it(tmp_path, args, names):
    one_line_error(maglev(*args, cwd=tmp_path), *names)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_debug_shows_the_traceback_behind_the_one_line(tmp_path):
    proc = maglev("design", "eimc", "--rate", "abc", "--debug", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" in proc.stderr and "FieldError" in proc.stderr  # a ConfigError
    assert proc.stderr.strip().splitlines()[-1].startswith("maglev design: error: --rate")


def test_a_closed_stdout_ends_quietly():
    """``maglev config --params-of eimc | head``: the reader goes before the schema is written."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "maglev", "config", "--params-of", "eimc"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # before the child has imported anything: its first write meets a closed pipe
    stderr = proc.stderr.read()
    assert proc.wait() == 141 and "BrokenPipeError" not in stderr and "Traceback" not in stderr, stderr


@pytest.mark.parametrize("where", ["file", "under-a-file", "missing-parent"])
def test_a_bad_out_is_one_line(tmp_path, where):
    (tmp_path / "f").write_text("")
    out = {"file": "f", "under-a-file": "f/run", "missing-parent": "no/such/run"}[where]
    proc = maglev("run", "servo", "--duration", "0.1", "--quiet", "--out", out, cwd=tmp_path)
    one_line_error(proc, "--out", repr(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_run_against_says_where_each_run_was_written(tmp_path):
    """With --against the top directory holds the comparison and each run a directory of its own:
    the closing line names them, and each one it names holds its trace."""
    proc = maglev("run", "servo", "--duration", "0.05", "--quiet", "--against", "piv", "--out", "o", cwd=tmp_path)
    last = proc.stdout.strip().splitlines()[-1]
    assert proc.returncode == 0 and last.endswith("each run's trace.csv in eimc/, piv/)"), proc.stdout
    assert (tmp_path / "o" / "eimc" / "trace.csv").is_file() and (tmp_path / "o" / "piv" / "trace.csv").is_file()
    assert not (tmp_path / "o" / "trace.csv").exists() and (tmp_path / "o" / "metrics.json").is_file()


def test_a_user_module_that_fails_to_import_is_named_with_its_error(tmp_path):
    (tmp_path / "broken_mod.py").write_text("x = 1\ny = x / 0\n")
    proc = maglev("config", "--params-of", "broken_mod:Thing", cwd=tmp_path)
    one_line_error(proc, "could not import broken_mod", "ZeroDivisionError: division by zero", "broken_mod.py:2")
