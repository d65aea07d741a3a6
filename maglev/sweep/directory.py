"""A sweep's directory, and resuming it: the plan, every finished point's rows, and the tables.

``sweep.json`` holds the plan; ``points/<index>.json`` each finished point's rows, written
atomically as the point finishes (a kill loses only the points in flight); ``sweep.csv`` and
``sweep.parquet`` every finished row.  A resume reads them back and trusts nothing it reads
(``sweep.json`` checked by a pydantic model, :class:`PlanFile`):
a file that is not what this module writes (empty, not JSON, rows of another shape or another
point, an index outside the plan) is a one-line ConfigError naming the file and what is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from maglev.outputs import write_json_atomic, write_rows
from maglev.sim.errors import ConfigError
from maglev.sim.status import RunStatus
from maglev.sweep.plan import SweepPlan

#: what a row's ``status`` may be: a run's (``sim.status.RunStatus``)
STATUSES = frozenset(status.value for status in RunStatus)


class PlanFile(BaseModel):
    """sweep.json as :meth:`SweepPlan.as_json` writes it: its entries and the JSON types they hold."""

    model_config = ConfigDict(strict=True)

    scenario: str
    base: dict[str, Any]
    points: list[dict[str, Any]]
    sweep_seed: Annotated[int, Field(ge=0)]


#: what each of sweep.json's entries must be, in words
PLAN_KINDS = {"scenario": "text", "base": "a table", "points": "a list of tables", "sweep_seed": "a whole number ≥ 0"}


def _kind(value: Any) -> str:
    return {dict: "a table", list: "a list", str: "text", bool: "true/false", type(None): "null"}.get(
        type(value), "a number" if isinstance(value, (int, float)) else type(value).__name__
    )


class SweepDirectory:
    """The files of one sweep (see the module's docstring)."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def _error(self, file: str, what: str) -> ConfigError:
        return ConfigError(f"--resume {str(self.path)!r}: {file} {what}")

    def _json(self, file: Path) -> Any:
        name = str(file.relative_to(self.path))
        try:
            text = file.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise self._error(name, "is not UTF-8 text") from None
        except OSError as error:
            raise self._error(name, f"cannot be read ({error.strerror})") from None
        if not text.strip():
            raise self._error(name, "is empty (a write cut short?); delete it to run that point again")
        try:
            return json.loads(text)
        except (ValueError, RecursionError) as error:
            raise self._error(name, f"is not JSON ({error}); delete it to run that point again") from None

    def start(self, plan: SweepPlan) -> None:
        write_json_atomic(self.path / "sweep.json", plan.as_json())

    def plan(self) -> SweepPlan:
        """The plan in ``sweep.json``, checked entry by entry."""
        if not (self.path / "sweep.json").is_file():
            raise ConfigError(f"--resume {str(self.path)!r}: not a sweep directory (it has no sweep.json)")
        data = self._json(self.path / "sweep.json")
        if not isinstance(data, dict):
            raise self._error(
                "sweep.json", f"must be a table of {', '.join(PlanFile.model_fields)}, found {_kind(data)}"
            )
        try:
            plan = PlanFile.model_validate(data)
        except ValidationError as errors:
            first = errors.errors()[0]
            name, *inner = first["loc"]
            if first["type"] == "missing":
                raise self._error("sweep.json", f"has no {name!r}") from None
            among = " among them" if inner else ""
            found = _kind(first["input"])
            raise self._error("sweep.json", f"{name!r} must be {PLAN_KINDS[str(name)]}, found {found}{among}") from None
        return SweepPlan(plan.scenario, plan.base, plan.points, plan.sweep_seed)

    def save(self, index: int, rows: list[dict]) -> None:
        write_json_atomic(self.path / "points" / f"{index:06d}.json", rows)

    def finished(self, plan: SweepPlan | None = None) -> dict[int, list[dict]]:
        """The rows of every point written so far, by index; with ``plan``, each file checked
        against it (its index among the plan's points, its rows of that very point)."""
        out = {}
        points = self.path / "points"
        if points.exists() and not points.is_dir():
            raise self._error("points", "is a file, not the directory of the finished points: move it away")
        for file in sorted(points.glob("*.json")):
            name = f"points/{file.name}"
            if not file.stem.isdigit():
                raise self._error(name, "is not a point's file (its name must be the point's index, 000003.json)")
            index = int(file.stem)
            if plan is not None and index >= len(plan.points):
                raise self._error(name, f"is point {index}, outside the plan's {len(plan.points)} points")
            rows = self._json(file)
            self._check_rows(name, index, rows, plan)
            out[index] = rows
        return out

    def _check_rows(self, name: str, index: int, rows: Any, plan: SweepPlan | None) -> None:
        """Rows as ``execution.run_point`` makes them: a non-empty list of tables, each with this
        point's ``index``, a ``status``, and (unless it failed) this point's settings."""
        if not isinstance(rows, list) or not rows:
            raise self._error(name, f"must hold a list of the point's rows, found {_kind(rows) if rows else 'none'}")
        for row in rows:
            if not isinstance(row, dict):
                raise self._error(name, f"must hold rows that are tables, found {_kind(row)}")
            if row.get("index") != index or isinstance(row.get("index"), bool):
                raise self._error(name, f"holds a row of point {row.get('index')!r}, not of point {index}")
            if row.get("status") not in STATUSES:
                raise self._error(name, f"holds a row without a run's status (found {row.get('status')!r})")
            if plan is None or row["status"] == RunStatus.ERROR:  # a failed point is run again, whatever it holds
                continue
            for key, value in plan.points[index].items():
                if row.get(key) != value:
                    raise self._error(
                        name, f"holds a row with {key} = {row.get(key)!r}, but the plan's point {index} has {value!r}"
                    )

    def write_tables(self, rows: list[dict]) -> None:
        write_rows(rows, self.path)


def resume_plan(directory: SweepDirectory, plan: SweepPlan) -> tuple[dict[int, list[dict]], set[int]]:
    """(the rows kept from ``directory``, the indices that need no run): every point finished
    without an ``error`` row.  A directory made for another plan is refused, naming what differs."""
    differences = plan.differences(directory.plan())
    if differences:
        raise ConfigError(f"--resume {str(directory.path)!r}: made for another sweep; " + "; ".join(differences))
    kept = {
        index: rows
        for index, rows in directory.finished(plan).items()
        if not any(row.get("status") == RunStatus.ERROR for row in rows)
    }
    return kept, set(kept)
