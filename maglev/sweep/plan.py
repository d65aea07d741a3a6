"""A sweep's plan: the points it runs, each checked before anything runs, and its bounded size.

What a sweep is asked for is one :class:`SweepRequest` (``maglev.request``'s style): the command
line parses its options' text into it, ``maglev.sweep_scenario`` passes its keywords, and both
go through :func:`plan_sweep`, so the API checks what the command checks (sizes, seeds, draw
counts), before anything runs.

A grid is every combination of its keys' values (``--grid key=v1,v2,…``, in a fixed order); a
Monte-Carlo sweep is N draws of each varied setting, uniform in ``base·(1 ± P/100)``
(``--vary key=±P%``), crossed with the grid.  Its size, ``∏ len(values) · N``, is known from the
options alone and is refused above ``MAX_POINTS`` before one point is made: the plan is built,
checked and written whole (``sweep.json``) so that a resume can compare it, and every point is a
run of seconds, so a larger sweep is days of work on a workstation and is better split.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import field_validator, model_validator

from maglev.request import AtLeastOne, Count, FieldError, Flag, OutDir, Request, literal, path_or_none
from maglev.sim.config import ALIASES, PLANT_FIELDS, RunConfig
from maglev.sim.fields import nominal_params
from maglev.sweep.seeds import draw_rng

#: the most points one sweep runs (grid points × Monte-Carlo draws); checking them takes seconds
MAX_POINTS = 10_000


def setting_key(key: str) -> str:
    """The setting's own name for an option's key (``lambda`` → ``controller.lambda_s``)."""
    return ALIASES.get(key.strip(), key.strip())


def _by_setting(field: str, table: dict[str, Any]) -> dict[str, Any]:
    """``table`` by each key's setting (``lambda`` → ``controller.lambda_s``); two keys of one
    setting (an alias and its name) are refused, naming the second."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = setting_key(key)
        if name in out:
            raise FieldError(field, f"names the setting {literal(name)} twice (an alias and its name?)", key=key)
        out[name] = value
    return out


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``--grid key=v1,v2,…`` items to {key: [its values as text]} (the request checks them)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise FieldError("grid", "must be key=v1,v2,...", item)
        if setting_key(key) in map(setting_key, grid):  # a later one would silently replace it
            raise FieldError("grid", "sweeps a setting a --grid before sweeps already: give its values once", item)
        grid[key.strip()] = [v.strip() for v in values.split(",")]
    return grid


def parse_vary(items: Iterable[str]) -> dict[str, float]:
    """``--vary key=±20%`` items to {key: 20.0}, the spread in percent (the request checks it)."""
    vary: dict[str, float] = {}
    for item in items:
        key, sep, spec = item.partition("=")
        match = re.fullmatch(r"\s*(?:±|\+-|\+/-)?\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*%\s*", spec)
        if not sep or not key.strip() or not match:
            raise FieldError("vary", "must be key=±P% (for example mass_kg=±20%)", item)
        if setting_key(key) in map(setting_key, vary):
            raise FieldError("vary", "varies a setting a --vary before varies already: give its spread once", item)
        vary[key.strip()] = float(match.group(1))
    return vary


class SweepRequest(Request):
    """``maglev sweep`` / ``maglev.sweep_scenario``: a scenario at every combination of ``grid``
    ({setting: values}) and, with ``monte_carlo`` N, at N draws of each ``vary`` setting within
    ±P % ({setting: P}); ``settings`` are the base run settings.  With ``resume`` (a directory
    of this very sweep: the same command again) ``out_dir`` is not used.  Its size is checked against
    :data:`MAX_POINTS` from the counts alone, before one point is made."""

    scenario: str
    settings: dict[str, Any] = {}
    grid: dict[str, list[Any]] = {}
    vary: dict[str, float] = {}
    monte_carlo: AtLeastOne | None = None
    sweep_seed: Count = 0
    workers: AtLeastOne | None = None
    batch: AtLeastOne | None = None  # None (or "auto"): execution.batch_size
    dask: str | None = None
    out_dir: OutDir = None
    force: Flag = False
    resume: Annotated[Path | None, path_or_none("resume")] = None
    progress: Flag = True

    @field_validator("batch", mode="before")
    @classmethod
    def _batch(cls, batch: Any) -> Any:
        if batch is None or batch == "auto":
            return None
        try:
            whole = int(batch) if not isinstance(batch, (bool, float)) else None
        except (TypeError, ValueError):
            whole = None
        if whole is None or whole < 1:
            raise FieldError("batch", "must be auto or a whole number ≥ 1 (points a task)", batch)
        return whole

    @field_validator("grid", "vary", mode="before")
    @classmethod
    def _keys(cls, table: Any, info: Any) -> Any:
        if isinstance(table, Mapping):
            bad = next((key for key in table if not isinstance(key, str)), None)
            if bad is not None:
                raise FieldError(info.field_name, "its keys must be setting names (text)", bad)
        return table

    @field_validator("grid", mode="after")
    @classmethod
    def _grid(cls, grid: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in grid.items():
            if not values:
                raise FieldError("grid", "a swept setting needs at least one value", key)
        return _by_setting("grid", grid)

    @field_validator("vary", mode="after")
    @classmethod
    def _vary(cls, vary: dict[str, float]) -> dict[str, float]:
        for key, percent in vary.items():
            if not 0 < percent < 100:
                raise FieldError("vary", "the spread must be in (0, 100) %", percent, key=key)
        return _by_setting("vary", vary)

    @model_validator(mode="after")
    def _together(self) -> SweepRequest:
        if self.resume is not None and self.out_dir is not None and self.out_dir.absolute() != self.resume.absolute():
            raise FieldError(  # the same command again may keep its --out: the directory it resumes
                "out_dir", "a resumed sweep goes on in its own directory ({resume}), not another", str(self.out_dir)
            )
        if self.monte_carlo is not None and not self.vary:
            raise FieldError("monte_carlo", "needs at least one {vary} setting=±P %", self.monte_carlo)
        if self.vary and self.monte_carlo is None:
            raise FieldError("vary", "needs {monte_carlo} N, the number of draws", dict(self.vary))
        check_size(self.grid, self.monte_carlo)
        return self

    @property
    def spreads(self) -> dict[str, float]:
        """{setting: the spread as a fraction}."""
        return {key: percent / 100 for key, percent in self.vary.items()}

    @property
    def swept(self) -> list[str]:
        return list(self.grid) + list(self.vary)


def check_size(grid: Mapping[str, list], monte_carlo: int | None) -> int:
    """The number of points the options ask for, or a FieldError naming the option, the size
    and ``MAX_POINTS`` when it is above it (computed from the counts: nothing is built)."""
    if monte_carlo is not None and monte_carlo < 1:
        raise FieldError("monte_carlo", "must be ≥ 1 draw", monte_carlo)
    counts = [len(values) for values in grid.values()]
    grid_size = math.prod(counts)
    size = grid_size * (monte_carlo or 1)
    if size <= MAX_POINTS:
        return size
    shape = " × ".join(map(str, counts))
    limit = f"more than the {MAX_POINTS} one sweep runs; split it into sweeps of at most that"
    if monte_carlo and grid_size > 1:
        raise FieldError("monte_carlo", f"× {{grid}}'s {shape} = {size} points, {limit}", monte_carlo)
    if monte_carlo:
        raise FieldError("monte_carlo", f"{size} points, {limit}", monte_carlo)
    raise FieldError("grid", f"{shape} = {size} points, {limit}" if len(counts) > 1 else f"{size} points, {limit}")


def grid_points(grid: Mapping[str, list]) -> list[dict]:
    """Every combination of the grid's values, in a fixed order (the last key fastest)."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))] if keys else [{}]


def monte_carlo_points(n: int, vary: Mapping[str, float], base: RunConfig, seed: int) -> list[dict]:
    """n draws, each setting uniform in base·(1 ± spread); plant constants default to the model's."""
    nominal = nominal_params().__dict__
    centre = {}
    for key in vary:
        value = base.get(key)
        if value is None and key in PLANT_FIELDS:
            value = nominal[key]
        if value is None:
            raise FieldError("vary", "has no base value to vary around: give the setting a value", key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FieldError("vary", "only numeric settings can vary", {key: value})
        if value == 0:  # a ladder's term off, a sensor's offset: ±P % of 0 is 0, every draw the same
            raise FieldError(
                "vary", "its base value is 0, and ±P % of 0 is 0: give it a value to vary around, or use {grid}", key
            )
        centre[key] = float(value)
    points = []
    for index in range(n):
        rng = draw_rng(seed, index)
        points.append({key: centre[key] * (1 + rng.uniform(-spread, spread)) for key, spread in vary.items()})
    return points


def sweep_points(scenario, base: Mapping, points: Iterable[Mapping], progress: bool = False) -> list[dict]:
    """The points a sweep runs, typed and checked before anything runs.

    A key that means nothing to a point's controller (λ for PIV) is dropped from that point,
    and points that become identical run once.  A bad value is a ConfigError naming it."""
    from tqdm import tqdm

    scenario.configs(base)
    start = scenario.base.with_applicable(base)
    out: list[dict] = []
    seen: set[str] = set()
    for point in tqdm(points, desc="checking the points", unit="point", disable=not progress, leave=False):
        kept = start.applicable(point)
        config = start.with_overrides(kept)
        scenario.configs(dict(base) | dict(kept))  # every variant of the scenario accepts it
        identity = config.model_dump_json()
        if identity in seen:
            continue
        seen.add(identity)
        out.append({setting_key(key): config.get(key) for key in kept})
    return out


@dataclass(frozen=True)
class SweepPlan:
    """What a sweep runs: the scenario, the base settings, every point and the sweep seed
    (``sweep.json``); two plans that differ cannot share a directory."""

    scenario: str
    base: dict
    points: list
    sweep_seed: int

    def as_json(self) -> dict:
        return {"scenario": self.scenario, "base": self.base, "points": self.points, "sweep_seed": self.sweep_seed}

    def differences(self, other: SweepPlan) -> list[str]:
        out = [
            f"{name}: {getattr(other, name)!r} there, {getattr(self, name)!r} here"
            for name in ("scenario", "base", "sweep_seed")
            if getattr(self, name) != getattr(other, name)
        ]
        if self.points != other.points:
            out.append(
                f"the points: {len(other.points)} there, {len(self.points)} here"
                + ("" if len(self.points) != len(other.points) else ", with other values")
            )
        return out


@dataclass(frozen=True)
class PlannedSweep:
    """A request made into points: the scenario, the points (typed, checked, deduplicated) and
    the plan written as ``sweep.json``."""

    request: SweepRequest
    scenario: Any  # scenarios.scenario.Scenario
    points: list[dict]
    plan: SweepPlan


def plan_sweep(request: SweepRequest) -> PlannedSweep:
    """Every point of ``request``, checked before anything runs (a ConfigError naming the first
    bad one); the one path of the command and the API."""
    from maglev.scenarios import registry

    scenario = registry.get(request.scenario)
    combos = grid_points(request.grid)
    if request.monte_carlo:
        start = scenario.base.with_applicable(request.settings)
        draws = monte_carlo_points(request.monte_carlo, request.spreads, start, request.sweep_seed)
        combos = [g | d for g in combos for d in draws]
    points = sweep_points(scenario, request.settings, combos, progress=request.progress)
    plan = SweepPlan(
        scenario.name,
        json.loads(json.dumps(dict(request.settings), default=str)),
        json.loads(json.dumps(points, default=str)),
        request.sweep_seed,
    )
    return PlannedSweep(request, scenario, points, plan)
