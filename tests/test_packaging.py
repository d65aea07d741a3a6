"""The distribution installs one import package, ``maglev``, and nothing else of ours: a user's
own ``controllers`` or ``scenarios`` package (common names) neither shadows ours nor is shadowed.

The wheel is built from this checkout (no build isolation: the venv already holds setuptools and
the pinned mujoco the plugin compiles against), installed into a folder of its own, and run from a
directory that holds the user's packages, so that both are first on ``sys.path``.
"""

import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The checkout's wheel, built from a copy of its tree (links kept): setuptools' build/ goes
    into the copy, so nothing is written into the checkout and no stale build/ of it is packed."""
    out, tree = tmp_path_factory.mktemp("wheel"), tmp_path_factory.mktemp("tree") / "checkout"
    outputs = shutil.ignore_patterns(".git", ".venv*", "build", "runs", "*.egg-info", "__pycache__", "*.so")
    shutil.copytree(ROOT, tree, symlinks=True, ignore=outputs)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(tree)],
        check=True,
        capture_output=True,
    )
    (built,) = out.glob("maglev_twin-*.whl")
    return built


@pytest.mark.slow  # builds the wheel (the C plugin compiled): run apart
def test_the_wheel_holds_maglev_and_its_metadata_only(wheel):
    with zipfile.ZipFile(wheel) as archive:
        top = {name.split("/")[0] for name in archive.namelist()}
        names = set(archive.namelist())
    assert {name for name in top if not name.endswith(".dist-info")} == {"maglev"}
    # the layers, the model and the compiled plugin are inside it
    layers = {"maglev/twin/plant.py", "maglev/controllers/eimc.py", "maglev/sim/loop.py", "maglev/scenarios/servo.py"}
    assert layers | {"maglev/models/maglev.xml", "maglev/data/example-recording.csv"} <= names
    assert any(name.startswith("maglev/twin/_electromagnet") and name.endswith(".so") for name in names)
    # every package of the checkout (maglev/ and its linked layers) is in it, with every module
    checkout = {str(path) for path in _package_files(ROOT / "maglev", "maglev")}
    assert checkout <= names, sorted(checkout - names)[:5]


def _package_files(folder: Path, prefix: str):
    """The .py files of the package at ``folder`` as the wheel names them (links followed)."""
    for path in sorted(folder.iterdir()):
        if path.is_dir() and (path / "__init__.py").exists():
            yield from _package_files(path, f"{prefix}/{path.name}")
        elif path.suffix == ".py":
            yield Path(prefix) / path.name


@pytest.mark.slow
def test_a_users_controllers_and_scenarios_packages_live_beside_it(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    project = tmp_path / "project"
    for name in ("controllers", "scenarios"):
        (project / name).mkdir(parents=True)
        (project / name / "__init__.py").write_text(f"WHOSE = 'the user {name}'\n")
    script = textwrap.dedent(
        """
        import controllers, scenarios, maglev
        assert controllers.WHOSE == "the user controllers" and scenarios.WHOSE == "the user scenarios"
        result = maglev.run("regulatory", controller="piv", duration_s=0.3)
        import contextlib, io
        from maglev.cli import main
        with contextlib.redirect_stdout(io.StringIO()) as listed:
            assert main(["list"]) == 0  # the command line is in the wheel too
        assert "servo" in listed.getvalue()
        import maglev.twin
        print(maglev.__file__, maglev.twin.__file__, result.runs[0].status)
        assert controllers.WHOSE == "the user controllers"
        """
    )
    env = {"PYTHONPATH": f"{project}:{site}", "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=project, env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    maglev_file, twin_file, status = done.stdout.split()
    assert Path(maglev_file).is_relative_to(site) and Path(twin_file).is_relative_to(site / "maglev")
    assert status == "ok"


@pytest.mark.parametrize("layer", ["twin", "controllers", "sim", "scenarios"])
def test_a_layer_imported_from_the_checkout_by_its_own_name_says_the_one_name(layer, monkeypatch):
    """From the checkout's root ``import twin`` would give a second copy of every class
    (``twin.plant.Plant is not maglev.twin.plant.Plant``): it is refused, naming maglev.twin."""
    import importlib

    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.delitem(sys.modules, layer, raising=False)
    with pytest.raises(
        ImportError, match=rf"^import maglev\.{layer}, not {layer}: the folder {layer}/ is maglev\.{layer}$"
    ) as refused:
        importlib.import_module(layer)
    assert "\n" not in str(refused.value)
    sys.modules.pop(layer, None)
    assert importlib.import_module(f"maglev.{layer}").__name__ == f"maglev.{layer}"


def test_plain_pytest_runs_from_the_checkout():
    pytest_script = Path(sys.executable).parent / "pytest"
    done = subprocess.run(
        [str(pytest_script), "-q", "--co", "-p", "no:cacheprovider", "tests/test_status.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    assert done.returncode == 0, done.stdout[-800:] + done.stderr[-800:]


@pytest.mark.slow
def test_the_sdist_builds_the_same_wheel_as_the_checkout(wheel, tmp_path):
    """The sdist is the repository's tree as far as the wheel goes: a wheel built from the
    unpacked sdist holds the very files of the checkout's wheel."""
    import tarfile

    from setuptools import build_meta

    sdist = tmp_path / "sdist"
    sdist.mkdir()
    here = Path.cwd()
    try:
        os.chdir(ROOT)
        name = build_meta.build_sdist(str(sdist))
    finally:
        os.chdir(here)
    with tarfile.open(sdist / name) as archive:
        archive.extractall(tmp_path / "src", filter="tar")
    (source,) = (tmp_path / "src").iterdir()
    again = tmp_path / "again"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(again),
            str(source),
        ],
        check=True,
        capture_output=True,
    )
    (rebuilt,) = again.glob("maglev_twin-*.whl")
    with zipfile.ZipFile(wheel) as a, zipfile.ZipFile(rebuilt) as b:
        assert sorted(a.namelist()) == sorted(b.namelist())
