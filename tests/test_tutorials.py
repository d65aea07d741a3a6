"""The tutorials as committed: executed top to bottom with their figures, linked from the README's
first screen; the checks docs/tutorials/run.py applies, on notebooks made to fail them; the example
recording the lab's tutorial calibrates.  (Executing them is CI's step, python docs/tutorials/run.py:
minutes, not the default suite's seconds.)"""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest

from maglev.data import EXAMPLE_COMMAND, EXAMPLE_RECORDING, EXAMPLE_TRUTH
from tests.support import load_script

tutorials = load_script("docs/tutorials/run.py")

#: the README's first screen: its opening lines, before the set-up commands' detail
FIRST_SCREEN_LINES = 30


def _notebook(*cells):
    return nbformat.v4.new_notebook(cells=list(cells))


def _code(count, *outputs):
    cell = nbformat.v4.new_code_cell("x = 1")
    cell.execution_count = count
    cell.outputs = list(outputs)
    return cell


FIGURE = nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo=", "text/plain": "<Figure>"})


def test_there_are_the_three_first_hours():
    assert [p.name for p in tutorials.notebooks()] == ["lab.ipynb", "rl.ipynb", "student.ipynb"]


@pytest.mark.parametrize("path", tutorials.notebooks(), ids=lambda p: p.stem)
def test_each_is_committed_executed_with_its_figures(path):
    notebook = nbformat.read(path, as_version=4)
    assert tutorials.problems(notebook) == []
    assert tutorials.figures(notebook) >= tutorials.MIN_FIGURES


@pytest.mark.parametrize("path", tutorials.notebooks(), ids=lambda p: p.stem)
def test_each_works_in_a_directory_of_its_own(path):
    """Nothing written into the checkout: the first code cell moves into a fresh temporary directory."""
    first = next(cell for cell in nbformat.read(path, as_version=4).cells if cell.cell_type == "code")
    assert "os.chdir(tempfile.mkdtemp(" in first.source


def test_the_readme_links_each_from_its_first_screen():
    screen = "\n".join(tutorials.README.read_text(encoding="utf-8").splitlines()[:FIRST_SCREEN_LINES])
    for path in tutorials.notebooks():
        assert f"(docs/tutorials/{path.name})" in screen, path.name


def test_the_checks_fail_what_they_must():
    assert tutorials.problems(_notebook(_code(1, FIGURE), _code(2))) == []
    error = nbformat.v4.new_output("error", ename="KeyError", evalue="'status'", traceback=[])
    assert tutorials.problems(_notebook(_code(1, FIGURE), _code(2, error))) == ["code cell 2 raised KeyError: 'status'"]
    assert tutorials.problems(_notebook(_code(1, FIGURE), _code(None))) == ["code cell 2 was not executed"]
    assert "out of order" in tutorials.problems(_notebook(_code(2, FIGURE), _code(1)))[0]
    assert tutorials.problems(_notebook(_code(1))) == ["0 figures shown; a tutorial shows at least 1"]
    late = tutorials.problems(_notebook(_code(1, FIGURE)), wall_s=tutorials.LIMIT_S)
    assert late == ["ran for 300 s; a tutorial runs in under 300 s"]


def test_the_example_recording_is_one_calibrate_reads():
    """1 kHz, 6 s, the columns a rig records, and made with the constants it says (the command
    holds each of them)."""
    from maglev.calibrate import load_recording

    recording = load_recording(EXAMPLE_RECORDING, expected_rate_hz=1000)
    assert recording.rate_hz == 1000 and len(recording.time_s) == 6000
    for name, value in EXAMPLE_TRUTH.items():
        assert f"--set {name}={value!r}" in EXAMPLE_COMMAND


@pytest.mark.slow  # starts a kernel (seconds): CI's tutorials step runs the real ones
def test_the_runner_fails_a_cell_that_raises_and_passes_one_that_draws(tmp_path):
    pytest.importorskip("nbclient")  # the docs extra
    pytest.importorskip("ipykernel")
    raises = tmp_path / "raises.ipynb"
    nbformat.write(_notebook(nbformat.v4.new_code_cell("raise KeyError('status')")), raises)
    draws = tmp_path / "draws.ipynb"
    source = "import tempfile\nimport matplotlib.pyplot as plt\nplt.plot([0, 1])\nprint(tempfile.gettempdir())"
    nbformat.write(_notebook(nbformat.v4.new_code_cell(source)), draws)
    _, failed = tutorials.execute(raises)
    assert not failed.passed and "code cell 1 raised KeyError: 'status'" in failed.problems
    executed, passed = tutorials.execute(draws)
    assert passed.passed and passed.figures == 1, passed.problems
    # the notebook's temporary files went into the runner's directory, which is gone
    shown = next(o["text"] for o in executed.cells[0].outputs if o.get("name") == "stdout").strip()
    assert "maglev-tutorial-" in shown and not Path(shown).exists()
