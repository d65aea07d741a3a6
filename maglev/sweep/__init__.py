"""Parameter sweeps: grids and Monte-Carlo draws of any run setting, in parallel, resumable.

Each point of a sweep is the scenario run with the base overrides (``maglev run``'s options) and
the point's own; its rows depend only on the sweep seed and its index.  One module per job:

- :mod:`~maglev.sweep.plan`: the points (grid, Monte-Carlo draws), checked, and their bound ``MAX_POINTS``;
- :mod:`~maglev.sweep.seeds`: every point's seeds, from the sweep seed and its index;
- :mod:`~maglev.sweep.point`: one point run, as table rows;
- :mod:`~maglev.sweep.batch`: many points run as one batch (the same rows);
- :mod:`~maglev.sweep.execution`: the points run on local processes or a Dask cluster, a batch a task;
- :mod:`~maglev.sweep.directory`: the sweep's directory, read back and checked on ``--resume``;
- :mod:`~maglev.sweep.summary`: mean, median, 5 % and 95 % per metric, the lost runs explained;
- :mod:`~maglev.sweep.labels`: axis labels with units, from the settings' declarations;
- :mod:`~maglev.sweep.figure`: the metric against what was swept (line, map, or a panel per setting);
- :mod:`~maglev.sweep.command`: ``maglev sweep``.
"""

from maglev.sweep.batch import run_points
from maglev.sweep.command import SAVE_EVERY_S, SweepOutcome, execute, sweep_command
from maglev.sweep.directory import SweepDirectory, resume_plan
from maglev.sweep.execution import (
    MAX_BATCH,
    MAX_RETRIES,
    MIN_BATCH,
    SweepInterrupted,
    batch_size,
    make_executor,
    run_sweep,
    sorted_rows,
)
from maglev.sweep.plan import (
    MAX_POINTS,
    PlannedSweep,
    SweepPlan,
    SweepRequest,
    check_size,
    grid_points,
    monte_carlo_points,
    parse_grid,
    parse_vary,
    plan_sweep,
    sweep_points,
)
from maglev.sweep.point import run_point
from maglev.sweep.seeds import run_seed
from maglev.sweep.summary import summarise

#: the figure's names, imported on first use: matplotlib is not imported with the package
_LAZY = {"map_figure": "maglev.sweep.figure", "sweep_figure": "maglev.sweep.figure"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "MAX_BATCH",
    "MAX_POINTS",
    "MAX_RETRIES",
    "MIN_BATCH",
    "SAVE_EVERY_S",
    "SweepDirectory",
    "SweepInterrupted",
    "PlannedSweep",
    "SweepOutcome",
    "SweepPlan",
    "SweepRequest",
    "batch_size",
    "check_size",
    "execute",
    "grid_points",
    "make_executor",
    "map_figure",
    "monte_carlo_points",
    "parse_grid",
    "parse_vary",
    "plan_sweep",
    "resume_plan",
    "run_point",
    "run_points",
    "run_seed",
    "run_sweep",
    "sorted_rows",
    "summarise",
    "sweep_command",
    "sweep_figure",
    "sweep_points",
]
