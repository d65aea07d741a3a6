"""The README's two set-up commands stay true: CI runs the test one verbatim."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _commands():
    return re.findall(r"```sh\n(.+?)\n```", (ROOT / "README.md").read_text())


def test_readme_has_exactly_two_setup_commands():
    commands = _commands()
    assert len(commands) == 2
    assert "pip install" in commands[0] and "maglev " in commands[0]
    assert "pytest" in commands[1]


def test_ci_runs_the_readme_test_command():
    assert _commands()[1] in (ROOT / ".ci" / "run").read_text().splitlines()


def test_the_python_api_section_names_what_maglev_exports():
    """Every ``maglev.NAME`` in the README's Python API section is in ``maglev.__all__``."""
    import maglev

    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python API") :]
    section = section[: section.index("\n## ", 1)]
    packages = {"api", "sweep", "calibrate", "scenarios"}  # subpackages the section names as such
    named = set(re.findall(r"\bmaglev\.([A-Za-z_]+)\b", section)) - packages - {"__version__"}
    assert named and named <= set(maglev.__all__), named - set(maglev.__all__)
