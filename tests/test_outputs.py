"""One output policy: a fresh runs/<command>/<UTC time>/ or --out, --force, latest, all or nothing."""

import os
import subprocess
import sys

import pytest

from maglev.outputs import OutputDir, check_out_path
from maglev.sim.errors import ConfigError


def test_an_output_is_staged_and_renamed_into_place(tmp_path):
    output = OutputDir.claim("x", tmp_path / "o")
    with output as staging:
        (staging / "a.txt").write_text("1")
        assert not (tmp_path / "o").exists()  # nothing final until the end
    assert (tmp_path / "o" / "a.txt").read_text() == "1"
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no staging left


def test_a_failure_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), OutputDir.claim("x", tmp_path / "o") as staging:
        (staging / "a.txt").write_text("1")
        raise RuntimeError("a failure half-way")
    assert list(tmp_path.iterdir()) == []


def test_force_writes_into_a_directory_only_once_the_new_files_are_complete(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(ConfigError, match="out_dir=.*pass force=True"):  # the API's names (the CLI's: cli.shown)
        OutputDir.claim("x", out)
    with pytest.raises(KeyboardInterrupt), OutputDir.claim("x", out, force=True):
        raise KeyboardInterrupt
    assert (out / "old.txt").exists()  # an interrupted --force keeps what was there
    with OutputDir.claim("x", out, force=True) as staging:
        (staging / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt", "old.txt"]  # what it did not write stays


def test_default_directories_are_fresh_utc_stamped_and_linked_as_latest(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    made = []
    for _ in range(2):
        output = OutputDir.claim("kind")
        with output as staging:
            (staging / "f").write_text("")
        made.append(output.path)
    assert made[0] != made[1] and all(p.parent.name == "kind" and p.name.endswith(("Z", "Z-2")) for p in made)
    assert (tmp_path / "runs" / "kind" / "latest").resolve() == (tmp_path / made[1]).resolve()


def _a_file(t):
    (t / "f").write_text("")
    return t / "f"


@pytest.mark.parametrize(
    "make, says",
    [
        (_a_file, "is a file"),
        (lambda t: _a_file(t) / "sub", "is a file, not a directory"),
        (lambda t: t / "missing" / "sub", "does not exist"),
    ],
)
def test_a_bad_out_path_is_one_line_naming_it(tmp_path, make, says):
    from maglev.cli import shown

    path = make(tmp_path)
    with pytest.raises(ConfigError, match=says) as error:
        check_out_path(path)
    for front_end, name in ((str(error.value), "out_dir="), (shown(error.value, "run"), "--out ")):
        assert front_end.startswith(name) and str(path) in front_end and "\n" not in front_end


#: the figures of ``test_100_figures_leave_memory_flat``, made in a fresh interpreter: the
#: resident set of a test process that has run other tests (a pytest-xdist worker, threads
#: left by a Dask client or a server) moves with them, not with the figures
FIGURES_IN_A_FRESH_PROCESS = """
import gc, os, weakref
import numpy as np
from maglev.figures import cps_figure

def resident_bytes():
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

f = np.linspace(0, 500, 256)
spectra = {"a": (f, np.cumsum(f)), "b": (f, np.cumsum(f) / 2)}
for _ in range(20):  # font caches and the like, made once
    cps_figure("warm-up", spectra)
gc.collect()
before = resident_bytes()
alive = [weakref.ref(cps_figure("a figure", spectra)) for _ in range(100)]
gc.collect()
print(sum(ref() is not None for ref in alive), resident_bytes() - before)
"""


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads the resident set from Linux's /proc")
def test_100_figures_leave_memory_flat():
    """Figures are freed with their last reference: none outlives it, and the resident set stays
    flat.  A kept figure of this size holds ≈ 0.9 MB (pyplot's manager keeps every figure it
    made: 100 of them grow the process by ~85 MB), so a 20 MB bound fails when more than ~20 of
    the 100 are kept, while the allocator's own slack stays well inside it."""
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [sys.executable, "-c", FIGURES_IN_A_FRESH_PROCESS], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr
    kept, grown_bytes = map(int, done.stdout.split())
    assert kept == 0
    assert grown_bytes < 20e6


def test_force_into_a_directory_overwrites_what_it_writes_and_keeps_the_rest(tmp_path):
    """``maglev report --out docs --force`` beside other documents: each written file replaces
    its namesake, nothing else in the directory is touched."""
    from maglev.outputs import OutputDir

    target = tmp_path / "docs"
    (target / "figures").mkdir(parents=True)
    (target / "plant.md").write_text("the user's own document")
    (target / "figures" / "theirs.png").write_bytes(b"theirs")
    (target / "results.md").write_text("old results")
    with OutputDir.claim("report", target, force=True) as staging:
        (staging / "figures").mkdir()
        (staging / "figures" / "fig6.png").write_bytes(b"new figure")
        (staging / "results.md").write_text("new results")
    assert (target / "results.md").read_text() == "new results"
    assert (target / "figures" / "fig6.png").read_bytes() == b"new figure"
    assert (target / "plant.md").read_text() == "the user's own document"
    assert (target / "figures" / "theirs.png").read_bytes() == b"theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["docs"]  # no staging left behind
