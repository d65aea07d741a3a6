"""The import rules of the layout (README, "Layout"): one import package, ``maglev``, whose
layers import downward only, and no module imports itself back through others.

    maglev.twin/         the plant                          imports nothing of ours
    maglev.controllers/  the control laws, no MuJoCo        imports nothing of ours but itself
    maglev.sim/          the closed loop                    twin, controllers
    maglev.scenarios/    the experiments                    sim (and below)
    maglev/ (the rest)   the application and public API     everything

The first four are the repository's top-level folders of those names (``maglev/twin`` is a link
to ``twin/``, and so on).  Every import statement counts, at module level or inside a function.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("twin", "controllers", "sim", "scenarios")
APP = "app"
MAY_IMPORT = {
    "twin": set(),
    "controllers": set(),
    "sim": {"twin", "controllers"},
    "scenarios": {"sim", "twin", "controllers"},
    APP: {"scenarios", "sim", "twin", "controllers"},
}


def layer(module: str) -> str:
    """``maglev.sim.loop`` → ``sim``; ``maglev.cli`` → the application layer."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else APP


def _modules():
    """Every module of ours and its file: maglev/ (rglob does not follow its links) and each layer."""
    for folder, prefix in [(ROOT / "maglev", ("maglev",))] + [(ROOT / name, ("maglev", name)) for name in LAYERS]:
        for path in sorted(folder.rglob("*.py")):
            parts = prefix + path.relative_to(folder).with_suffix("").parts
            yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in names if name.split(".")[0] == "maglev" and name != "maglev"}


GRAPH = {module: _imports(path) for module, path in _modules()}


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_run_downward_only(module):
    own = layer(module)
    upward = sorted(name for name in GRAPH[module] if layer(name) != own and layer(name) not in MAY_IMPORT[own])
    assert not upward, f"{module} imports {upward}, against the layout"


def test_no_import_cycles():
    known = set(GRAPH)

    def edges(module):  # "from a.b import c" is a.b, or a.b.c where c is a module
        return {name for name in GRAPH[module] if name in known and name != module}

    state: dict[str, int] = {}
    path: list[str] = []

    def visit(module):
        state[module] = 1
        path.append(module)
        for target in sorted(edges(module)):
            if state.get(target) == 1:
                cycle = path[path.index(target) :] + [target]
                pytest.fail("import cycle: " + " → ".join(cycle))
            if target not in state:
                visit(target)
        path.pop()
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module)


def test_controllers_do_not_import_mujoco():
    """A controller sees numbers, so it could drive the real plant."""
    modules = ", ".join(m for m in GRAPH if layer(m) == "controllers")
    code = (
        f"import sys, {modules}; "
        "assert 'mujoco' not in sys.modules, 'mujoco imported'; "
        "assert not [m for m in sys.modules if m.startswith('maglev.') and not m.startswith('maglev.controllers')]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_serve_binds_before_it_imports_the_physics():
    """``maglev serve --set …`` binds its socket before anything imports mujoco or reads the run's
    settings (sim.config): a client started with the twin is never refused while it builds."""
    code = (
        "import sys\n"
        "import maglev.sil.command as command\n"
        "class Bound(Exception): pass\n"
        "def endpoint(host, port):\n"
        "    early = [m for m in ('mujoco', 'maglev.sim.config', 'maglev.twin') if m in sys.modules]\n"
        "    assert not early, f'imported before the bind: {early}'\n"
        "    raise Bound\n"
        "command.TwinEndpoint = endpoint\n"
        "from maglev.cli import main\n"
        "try:\n"
        "    main(['serve', 'servo', '--set', 'duration_s=1', '--port', '0'])\n"
        "except Bound:\n"
        "    print('bound first')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "bound first" in done.stdout, done.stderr
