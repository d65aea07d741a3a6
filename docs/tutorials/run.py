"""The tutorials (``docs/tutorials/*.ipynb``) executed top to bottom, each on a fresh kernel.

A tutorial passes when every cell runs without an error, it shows at least ``MIN_FIGURES``
figure (an ``image/png`` output: Matplotlib's inline figures, an image displayed) and it ran in
under ``LIMIT_S`` of wall time.  Each runs in a fresh temporary directory (the notebooks change
into one of their own as well), with the interpreter's ``bin`` first on ``PATH`` so that a
cell's ``!maglev …`` is this installation's, and ``MUJOCO_GL=egl`` for MuJoCo's renders:

    python docs/tutorials/run.py                 # execute each, check it, write nothing (CI)
    python docs/tutorials/run.py --write         # the same, and store each executed notebook in place
    python docs/tutorials/run.py --write rl      # only those whose name holds "rl"
    python docs/tutorials/run.py --jobs 2        # two at a time, each in its own process (CI)

Exit 0 when every tutorial passed, 1 otherwise (each failure one line naming the notebook).
The RL tutorial needs the ``rl`` extra; all need the ``docs`` extra (nbclient, ipykernel).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import os
import re
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "docs" / "tutorials"
README = ROOT / "README.md"
#: the issue's limit for one tutorial on 2 cores [s]
LIMIT_S = 300.0
#: the figures a tutorial must show, at least
MIN_FIGURES = 1
#: one cell's limit [s]: the whole tutorial's, so a hung cell fails within it
CELL_TIMEOUT_S = int(LIMIT_S)
ANSI = re.compile(r"\x1b\[[0-9;]*m")  # IPython's colours in a traceback


@dataclass(frozen=True)
class Outcome:
    """One tutorial's execution: how long it took [s], its figures, what is wrong (empty: passed)."""

    path: Path
    wall_s: float
    figures: int
    problems: tuple[str, ...]

    @property
    def passed(self) -> bool:
        return not self.problems


def notebooks(names: Sequence[str] = ()) -> list[Path]:
    """The tutorials, those whose file name holds one of ``names`` if any are given."""
    found = sorted(TUTORIALS.glob("*.ipynb"))
    return [p for p in found if not names or any(n in p.name for n in names)]


def figures(notebook: Any) -> int:
    """How many ``image/png`` outputs the notebook's code cells show."""
    return sum(
        "image/png" in output.get("data", {})
        for cell in notebook.cells
        if cell.cell_type == "code"
        for output in cell.get("outputs", [])
    )


def problems(notebook: Any, wall_s: float | None = None) -> list[str]:
    """What keeps an executed notebook from passing: an error output, a cell not run, too few
    figures, more than ``LIMIT_S`` of wall time (when given)."""
    found = []
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    for index, cell in enumerate(code):
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                found.append(f"code cell {index + 1} raised {output.get('ename')}: {output.get('evalue')}")
        if cell.get("execution_count") is None:
            found.append(f"code cell {index + 1} was not executed")
    counts = [cell.get("execution_count") for cell in code]
    if all(c is not None for c in counts) and counts != list(range(1, len(code) + 1)):
        found.append(f"the cells ran out of order ({counts}): run it top to bottom on a fresh kernel")
    shown = figures(notebook)
    if shown < MIN_FIGURES:
        found.append(f"{shown} figures shown; a tutorial shows at least {MIN_FIGURES}")
    if wall_s is not None and wall_s >= LIMIT_S:
        found.append(f"ran for {wall_s:.0f} s; a tutorial runs in under {LIMIT_S:.0f} s")
    return found


def kernel_env(workdir: str) -> dict[str, str]:
    """The kernel's environment: this interpreter's ``bin`` first on ``PATH``, MuJoCo headless,
    and ``workdir`` as the temporary directory (the notebook's own ``mkdtemp`` goes inside it)."""
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env.setdefault("MUJOCO_GL", "egl")
    env["TMPDIR"] = workdir
    env.pop("MPLBACKEND", None)  # the kernel's inline backend shows the figures
    return env


def execute(path: Path) -> tuple[Any, Outcome]:
    """Run ``path`` on a fresh kernel in a temporary directory (removed after): the executed
    notebook and its outcome."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    executed = nbformat.read(path, as_version=4)
    stopped: list[str] = []
    with tempfile.TemporaryDirectory(prefix="maglev-tutorial-") as workdir:
        client = NotebookClient(
            executed,
            timeout=CELL_TIMEOUT_S,
            kernel_name="python3",
            resources={"metadata": {"path": workdir}},
            record_timing=False,  # no timestamps in the committed notebooks
        )
        began = time.perf_counter()
        try:
            client.execute(env=kernel_env(workdir))  # the kernel starts in the resources' path
        except CellExecutionError:
            pass  # the cell's error output says what: problems() reports it
        except (CellTimeoutError, DeadKernelError) as error:
            stopped.append(f"{type(error).__name__}: {ANSI.sub('', str(error)).strip().splitlines()[-1]}")
        wall_s = time.perf_counter() - began
    found = stopped + problems(executed, wall_s)
    return executed, Outcome(path, wall_s, figures(executed), tuple(found))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python docs/tutorials/run.py", description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help="run only the tutorials whose file name holds one of these")
    parser.add_argument("--write", action="store_true", help="store each executed notebook in place, outputs included")
    parser.add_argument(
        "--failed-to", type=Path, help="store a failed tutorial, executed as far as it ran, in this directory"
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="tutorials executed at once, each in its own process (default 1: each one's wall time its own)",
    )
    args = parser.parse_args(argv)
    if args.jobs < 1:
        print(f"{parser.prog}: error: --jobs = {args.jobs}: must be a whole number ≥ 1", file=sys.stderr)
        return 2
    chosen = notebooks(args.names)
    if not chosen:
        print(f"{parser.prog}: error: no tutorial in {TUTORIALS} matches {args.names}", file=sys.stderr)
        return 2
    failed = 0
    with concurrent.futures.ProcessPoolExecutor(args.jobs) if args.jobs > 1 else contextlib.nullcontext() as pool:
        runs = pool.map(execute, chosen) if pool is not None else map(execute, chosen)
        for path, (executed, outcome) in zip(chosen, runs):
            failed += report(path, executed, outcome, args)
    return 1 if failed else 0


def report(path: Path, executed: Any, outcome: Outcome, args: argparse.Namespace) -> bool:
    """Print one tutorial's outcome, store it as ``--write`` and ``--failed-to`` say; whether it failed."""
    import nbformat

    verdict = "passed" if outcome.passed else "FAILED"
    print(f"{path.name}: {verdict} in {outcome.wall_s:.0f} s, {outcome.figures} figures", flush=True)
    for problem in outcome.problems:
        print(f"  {path.name}: {problem}", flush=True)
    if args.failed_to and not outcome.passed:
        args.failed_to.mkdir(parents=True, exist_ok=True)
        nbformat.write(executed, args.failed_to / path.name)
    if args.write and outcome.passed:
        staged = path.with_name(f".{path.name}.tmp")
        nbformat.write(executed, staged)
        staged.replace(path)  # atomic: a tutorial is never half-written
    return not outcome.passed


if __name__ == "__main__":
    sys.exit(main())
