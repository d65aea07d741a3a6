"""A scenario: a base configuration, its variants (run side by side) and its metrics.

Scenarios are declarative: each module in this package defines one ``SCENARIO``.  Running
it applies each variant's overrides to the base, then the user's overrides on top (the user
wins).  An override applies only where it means something: a variant's λ is dropped for a
controller that has no λ, and a user's ``controller.KEY`` applies to the variants whose
controller has that key (and is an error if none has).  A variant that changes nothing is
not a variant, and variants that become identical run once; runs of different controllers
are never merged (two objects given in Python are two controllers, ``sim.registry``).  A
scenario whose controller is its experiment (``fixed_controller``) refuses another one.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from maglev.sim.config import ALIASES, CONTROLLER_PREFIX, RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.runner import RunResult, prepare, run


@dataclass(frozen=True)
class Variant:
    """One run of a scenario: a label for tables and figures, a directory name, overrides."""

    label: str
    slug: str = "run"
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not re.fullmatch(r"[a-z0-9][a-z0-9.\-]*", self.slug):
            raise ValueError(f"variant slug = {self.slug!r}: must be lower-case letters, digits, '.' or '-'")


@dataclass(frozen=True)
class Scenario:
    """One experiment: what it reproduces, how to run it, what to measure.

    ``metrics(result)`` gives one run's metrics; ``combine(results)`` (optional) metrics that
    compare the variants (e.g. the λ comparison, the CPS of EIMC against PIV).
    """

    name: str
    title: str
    description: str
    base: RunConfig
    metrics: Callable[[RunResult], dict]
    variants: tuple[Variant, ...] = (Variant("run"),)
    combine: Callable[[list[tuple[Variant, RunResult, dict]]], dict] | None = None
    #: overrides for a short version of the scenario (``maglev report --quick``, the tests)
    quick: Mapping[str, Any] = field(default_factory=lambda: {"duration_s": 10.0})
    #: why the base's controller is part of the experiment and no other can replace it ("": any can)
    fixed_controller: str = ""

    def configs(
        self, overrides: Mapping[str, Any] | None = None, against: Sequence[str] = ()
    ) -> list[tuple[Variant, RunConfig]]:
        """Every run: the variants with the user's ``overrides``, then the same for each controller
        in ``against`` (``--against piv,eimc``), labelled by the controller.  The user's
        ``controller.KEY`` settings are the main controller's: the others keep their own."""
        overrides = dict(overrides or {})
        if self.fixed_controller and ("controller" in overrides or against):
            asked = overrides.get("controller", ", ".join(against))
            raise ConfigError(
                f"controller = {asked!r}: scenario {self.name!r} runs no position controller "
                f"({self.fixed_controller}); choose another scenario"
            )
        out = self._configs(overrides, labelled="" if self.fixed_controller else "main")
        if against:  # runs side by side, each in a directory named by its slug: the unnamed one's is its controller's
            out = [(_by_controller(v, c) if v.slug == "run" else v, c) for v, c in out]
        shared = {
            key: value
            for key, value in overrides.items()
            if key != "controller_params" and not ALIASES.get(key, key).startswith(CONTROLLER_PREFIX)
        }
        for controller in against:
            for variant, config in self._configs(shared | {"controller": controller}, labelled="all"):
                if all(config != seen for _, seen in out):
                    out.append((variant, config))
        return out

    def _configs(self, overrides: dict[str, Any], labelled: str) -> list[tuple[Variant, RunConfig]]:
        """The variants with ``overrides``; ``labelled``: "" keeps their labels, "main" names
        each run by its controller too where its variant does not choose the controller (the
        slug kept: claims find runs by it), "all" names every run by its controller, slug included."""
        out: list[tuple[Variant, RunConfig]] = []
        used: set[str] = set()
        for variant in self.variants:
            varied = self.base.with_applicable(variant.overrides)
            kept = varied.applicable(overrides)
            config = varied.with_overrides(kept)
            used |= set(kept)
            if variant.overrides and not _still_set(variant.overrides, varied, overrides):
                variant = Variant("run")  # the user's settings left nothing of this variant
            if labelled == "all":
                variant = _by_controller(variant, config)
            elif labelled == "main" and "controller" not in variant.overrides:
                variant = dataclasses.replace(variant, label=_by_controller(variant, config).label)
            if all(config != seen for _, seen in out):
                out.append((variant, config))
        unused = set(overrides) - used
        if unused:  # applies to no variant: the error names the key, for the user's controller
            out[0][1].with_overrides({key: overrides[key] for key in unused})
        return out


def _by_controller(variant: Variant, config: RunConfig) -> Variant:
    """The variant named by its controller too, for a table of several controllers."""
    label, slug = config.controller_label, re.sub(r"[^a-z0-9.\-]+", "-", config.controller.lower()).strip("-.")
    if variant.slug == "run":
        return Variant(label, slug, variant.overrides)
    return Variant(f"{label}, {variant.label}", f"{slug}-{variant.slug}", variant.overrides)


def _still_set(variant_overrides: Mapping[str, Any], varied: RunConfig, overrides: Mapping[str, Any]) -> bool:
    """Whether anything a variant set survives the user's ``overrides``: a key the variant's
    controller has, that the user does not set, and (for a controller parameter) that the
    user does not wipe by naming another controller."""
    user = {ALIASES.get(key, key) for key in overrides}
    other_controller = overrides.get("controller", varied.controller) != varied.controller
    for key in varied.applicable(variant_overrides):
        name = ALIASES.get(key, key)
        if name in user or (other_controller and name.startswith(CONTROLLER_PREFIX)):
            continue
        return True
    return False


@dataclass
class ScenarioResult:
    scenario: Scenario
    runs: list[tuple[Variant, RunResult, dict]]
    combined: dict

    def metrics_payload(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "title": self.scenario.title,
            "description": self.scenario.description,
            "runs": [
                {"variant": v.label, "config": r.config.as_dict(), "metrics": m} | r.summary() for v, r, m in self.runs
            ],
            "combined": self.combined,
        }

    def table(self) -> str:
        """Metrics of every run as an aligned text table (the unit is in each metric's name)."""
        runs = self.runs
        names = []
        for _, _, metrics in runs:  # scalars only: lists and tables are in metrics.json
            names += [n for n, v in metrics.items() if n not in names and not isinstance(v, (list, dict))]
        header = ["metric"] + [v.label for v, _, _ in runs]
        rows = [
            ["status"] + [r.outcome.status.value for _, r, _ in runs],
            ["t_end_s"] + [f"{r.outcome.t_end_s:.3f}" for _, r, _ in runs],
            ["realtime_factor"] + [f"{r.realtime_factor:.1f}" for _, r, _ in runs],
        ]
        for name in names:
            rows.append([name] + [_cell_text(m.get(name)) for _, _, m in runs])
        widths = [max(len(row[i]) for row in [header] + rows) for i in range(len(header))]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) for row in [header] + rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


def _cell_text(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def run_scenario(
    scenario: Scenario,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    on_run: Callable[[Variant, RunResult, dict], None] | None = None,
    against: Sequence[str] = (),
) -> ScenarioResult:
    """Run every variant.  Each variant's controller is designed once, all of them before the
    first run (a design that rejects its settings stops the scenario before anything ran);
    ``on_run(variant, result, metrics)`` is called as each run finishes (to write it);
    ``against`` adds each of those controllers' runs (``Scenario.configs``)."""
    prepared = [(variant, prepare(config)) for variant, config in scenario.configs(overrides, against)]
    runs = []
    for variant, ready in prepared:
        result = run(ready, progress=progress, description=f"{scenario.name} {variant.label}")
        runs.append((variant, result, scenario.metrics(result)))
        if on_run is not None:
            on_run(*runs[-1])
    combined = scenario.combine(runs) if scenario.combine else {}
    return ScenarioResult(scenario, runs, combined)


def quick(scenario: Scenario) -> Scenario:
    """The scenario's short version: its ``quick`` overrides applied to the base."""
    return dataclasses.replace(scenario, base=scenario.base.with_overrides(dict(scenario.quick)))
