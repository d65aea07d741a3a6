"""A sweep's plan: the points it runs, each checked before anything runs, and its bounded size.

A grid is every combination of its keys' values (``--grid key=v1,v2,…``, in a fixed order); a
Monte-Carlo sweep is N draws of each varied setting, uniform in ``base·(1 ± spread)``
(``--vary key=±P%``), crossed with the grid.  Its size, ``∏ len(values) · N``, is known from the
options alone and is refused above ``MAX_POINTS`` before one point is made: the plan is built,
checked and written whole (``sweep.json``) so that a resume can compare it, and every point is a
run of seconds, so a larger sweep is days of work on a workstation and is better split.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from maglev.sim.config import ALIASES, PLANT_FIELDS, RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.fields import nominal_params
from maglev.sweep.seeds import draw_rng

#: the most points one sweep runs (grid points × Monte-Carlo draws); checking them takes seconds
MAX_POINTS = 10_000


def setting_key(key: str) -> str:
    """The setting's own name for an option's key (``lambda`` → ``controller.lambda_s``)."""
    return ALIASES.get(key.strip(), key.strip())


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``key=v1,v2,…`` items to {setting: [its values as text]}; each point checks them."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not values.strip():
            raise ConfigError(f"--grid {item!r}: must be key=v1,v2,...")
        grid[setting_key(key)] = [v.strip() for v in values.split(",")]
    return grid


def parse_vary(items: Iterable[str]) -> dict[str, float]:
    """``key=±20%`` items to {setting: 0.2}."""
    vary = {}
    for item in items:
        key, sep, spec = item.partition("=")
        match = re.fullmatch(r"\s*(?:±|\+-|\+/-)?\s*([0-9.]+)\s*%\s*", spec)
        if not sep or not match:
            raise ConfigError(f"--vary {item!r}: must be key=±P% (for example mass_kg=±20%)")
        try:
            fraction = float(match.group(1)) / 100
        except ValueError:
            raise ConfigError(f"--vary {item!r}: {match.group(1)!r} is not a number") from None
        if not 0 < fraction < 1:
            raise ConfigError(f"--vary {item!r}: the spread must be in (0, 100) %")
        vary[setting_key(key)] = fraction
    return vary


def check_size(grid: Mapping[str, list], monte_carlo: int | None) -> int:
    """The number of points the options ask for, or a ConfigError naming the option, the size
    and ``MAX_POINTS`` when it is above it (computed from the counts: nothing is built)."""
    if monte_carlo is not None and monte_carlo < 1:
        raise ConfigError(f"--monte-carlo {monte_carlo}: must be ≥ 1 draw")
    counts = [len(values) for values in grid.values()]
    grid_size = math.prod(counts)
    size = grid_size * (monte_carlo or 1)
    if size <= MAX_POINTS:
        return size
    shape = " × ".join(map(str, counts))
    if monte_carlo and grid_size > 1:
        what = f"--grid × --monte-carlo: {shape} × {monte_carlo} = {size} points"
    elif monte_carlo:
        what = f"--monte-carlo {monte_carlo}: {size} points"
    else:
        what = f"--grid: {shape} = {size} points" if len(counts) > 1 else f"--grid: {size} points"
    raise ConfigError(f"{what}, more than the {MAX_POINTS} one sweep runs; split it into sweeps of at most that")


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
            raise ConfigError(f"--vary {key}: it has no base value to vary around; set one with --set {key}=…")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"--vary {key}: only numeric settings can vary (it is {value!r})")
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
