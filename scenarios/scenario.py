"""A scenario: a base configuration, its variants (run side by side) and its metrics.

Scenarios are declarative: each module in this package defines one ``SCENARIO``.  Running
it applies each variant's overrides to the base, then the user's overrides on top (the user
wins; variants that become identical run once).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from scenarios.config import ALIASES, RunConfig
from scenarios.runner import RunResult, run, write_run


@dataclass(frozen=True)
class Variant:
    """One run of a scenario: a label for tables and figures, a directory name, overrides."""

    label: str
    slug: str = "run"
    overrides: Mapping = field(default_factory=dict)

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
    quick: Mapping = field(default_factory=lambda: {"duration_s": 10.0})

    def configs(self, overrides: Mapping | None = None) -> list[tuple[Variant, RunConfig]]:
        overrides = dict(overrides or {})
        out: list[tuple[Variant, RunConfig]] = []
        for variant in self.variants:
            config = self.base.with_overrides(dict(variant.overrides)).with_overrides(overrides)
            if variant.overrides and {ALIASES.get(k, k) for k in overrides} >= set(variant.overrides):
                variant = Variant("run")  # the user's settings replaced everything this variant set
            if all(config != seen for _, seen in out):
                out.append((variant, config))
        return out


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
            "runs": [{"variant": v.label, "controller": r.config.controller, "config": r.config.as_dict(),
                      "metrics": m} | r.summary() for v, r, m in self.runs],
            "combined": self.combined,
        }

    def table(self) -> str:
        """Metrics of every run as an aligned text table (the unit is in each metric's name)."""
        runs = self.runs
        names = []
        for _, _, metrics in runs:
            names += [n for n in metrics if n not in names]
        header = ["metric"] + [v.label for v, _, _ in runs]
        rows = [["status"] + [r.outcome.status.value for _, r, _ in runs],
                ["t_end_s"] + [f"{r.outcome.t_end_s:.3f}" for _, r, _ in runs],
                ["realtime_factor"] + [f"{r.realtime_factor:.1f}" for _, r, _ in runs]]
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


def validate(scenario: Scenario, overrides: Mapping | None = None) -> None:
    """Every variant's configuration and controller design, checked before anything runs."""
    from scenarios.build import build_controller
    from scenarios.runner import nominal_plant

    for _, config in scenario.configs(overrides):
        build_controller(config.controller_settings(), nominal_plant(config.rate_hz))


def run_scenario(scenario: Scenario, overrides: Mapping | None = None, out_dir: Path | None = None,
                 progress: bool = True) -> ScenarioResult:
    """Run every variant; with ``out_dir``, write each run's trace, metrics and figure as soon
    as it finishes (so an interrupted scenario keeps its finished runs), then the combined
    metrics.json and figure.png."""
    runs = []
    configs = scenario.configs(overrides)
    single = len(configs) == 1
    for variant, config in configs:
        result = run(config, progress=progress, description=f"{scenario.name} {variant.label}")
        runs.append((variant, result, scenario.metrics(result)))
        if out_dir is not None:
            _write_variant(scenario, runs[-1], Path(out_dir) if single else Path(out_dir) / variant.slug, single)
    combined = scenario.combine(runs) if scenario.combine else {}
    outcome = ScenarioResult(scenario, runs, combined)
    if out_dir is not None and not single:
        _write_summary(outcome, Path(out_dir))
    return outcome


def _write_variant(scenario: Scenario, run_: tuple, run_dir: Path, single: bool) -> None:
    from scenarios.figures import scenario_figure
    from scenarios.io import save_figure_atomic

    variant, result, metrics = run_
    write_run(result, run_dir, metrics, {"scenario": scenario.name, "variant": variant.label,
                                         "controller": result.config.controller})
    title = scenario.title if single else f"{scenario.title} — {variant.label}"
    save_figure_atomic(scenario_figure(title, [(variant, result)]), run_dir / "figure.png", dpi=110)


def _write_summary(outcome: ScenarioResult, out_dir: Path) -> None:
    from scenarios.figures import scenario_figure
    from scenarios.io import save_figure_atomic, write_json_atomic

    fig = scenario_figure(outcome.scenario.title, [(v, r) for v, r, _ in outcome.runs])
    save_figure_atomic(fig, out_dir / "figure.png", dpi=110)
    write_json_atomic(out_dir / "metrics.json", outcome.metrics_payload())


def quick(scenario: Scenario) -> Scenario:
    """The scenario's short version: its ``quick`` overrides applied to the base."""
    return dataclasses.replace(scenario, base=scenario.base.with_overrides(dict(scenario.quick)))
