"""The application's operations, for the command line and for Python (``import maglev``).

Each takes settings as ``RunConfig.with_overrides`` does (field names, aliases,
``controller.KEY``), checks everything before it writes anything, and writes its outputs
through ``maglev.outputs``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglev.outputs import (
    fresh_out_dir,
    mark_latest,
    save_figure_atomic,
    write_json_atomic,
    write_scenario_run,
    write_scenario_summary,
)
from maglev.scenarios import registry as scenarios
from maglev.scenarios.scenario import ScenarioResult, Variant, run_scenario
from maglev.sim import registry as controllers
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.loop import Trace
from maglev.sim.registry import ControllerLike
from maglev.sim.runner import RunResult


def settings(
    controller: ControllerLike | None = None, controller_params: Mapping[str, Any] | None = None, **values: Any
) -> dict[str, Any]:
    """Keyword settings as overrides: ``controller`` may be a name, ``module:attr``, a class or
    factory of (params, plant), or a ready controller object; ``controller_params`` its
    parameters."""
    overrides = dict(values)
    if controller is not None:
        overrides["controller"] = controllers.as_ref(controller)
    if controller_params:
        overrides["controller_params"] = dict(controller_params)
    return overrides


def run(
    scenario: str = "servo",
    controller: ControllerLike | None = None,
    *,
    against: Iterable[ControllerLike] = (),
    out_dir: Path | str | None = None,
    progress: bool = False,
    controller_params: Mapping[str, Any] | None = None,
    **values: Any,
) -> ScenarioResult:
    """Run a scenario with any controller; returns its runs and metrics.

    ``maglev.run("servo", controller=MyController, duration_s=10)``; ``against=["piv"]`` adds
    those controllers' runs; with ``out_dir`` the runs are written there as ``maglev run``
    writes them.
    """
    overrides = settings(controller, controller_params, **values)
    refs = [controllers.as_ref(name) for name in against]
    if out_dir is None:
        return run_scenario(scenarios.get(scenario), overrides, progress=progress, against=refs)
    outcome, _ = run_scenario_to(scenario, overrides, out_dir, force=True, progress=progress, against=refs)
    return outcome


@dataclass(frozen=True)
class Run:
    """One run of a scenario, as a test reads it: its status, metrics and trace (SI units)."""

    label: str
    status: str
    t_end_s: float
    metrics: dict[str, Any]
    trace: Trace
    config: RunConfig


@dataclass(frozen=True)
class ScenarioRuns:
    """Every run of a scenario; ``status``, ``metrics`` and ``trace`` are the first run's."""

    scenario: str
    runs: tuple[Run, ...]
    combined: dict[str, Any]

    @property
    def status(self) -> str:
        return self.runs[0].status

    @property
    def metrics(self) -> dict[str, Any]:
        return self.runs[0].metrics

    @property
    def trace(self) -> Trace:
        return self.runs[0].trace

    def __getitem__(self, label: str) -> Run:
        """The run labelled ``label`` (``result["PIV"]``)."""
        for run_ in self.runs:
            if run_.label == label:
                return run_
        raise KeyError(f"no run labelled {label!r}; the runs: {', '.join(r.label for r in self.runs)}")


def scenario_result(
    scenario: str = "servo",
    controller: ControllerLike | None = None,
    *,
    against: Iterable[ControllerLike] = (),
    controller_params: Mapping[str, Any] | None = None,
    **values: Any,
) -> ScenarioRuns:
    """``run``'s result in the form a test reads (the ``maglev_scenario`` fixture)."""
    outcome = run(scenario, controller, against=against, controller_params=controller_params, **values)
    runs = tuple(
        Run(
            variant.label if len(outcome.runs) > 1 else result.controller_label,
            result.outcome.status.value,
            result.outcome.t_end_s,
            metrics,
            result.trace,
            result.config,
        )
        for variant, result, metrics in outcome.runs
    )
    return ScenarioRuns(outcome.scenario.name, runs, outcome.combined)


def run_scenario_to(
    name: str,
    overrides: Mapping[str, Any],
    out: Path | str | None,
    force: bool = False,
    progress: bool = True,
    against: Sequence[str] = (),
) -> tuple[ScenarioResult, Path]:
    """Run scenario ``name``, writing each run as it finishes into ``out`` (default: a fresh
    ``runs/<scenario>/<time>/``); an explicit ``out`` that is not empty needs ``force``."""
    scenario = scenarios.get(name)
    configs = scenario.configs(overrides, against)  # every setting checked before a directory is made
    out_dir = fresh_out_dir(scenario.name, out, force)
    single = len(configs) == 1

    def write(variant: Variant, result: RunResult, metrics: dict[str, Any]) -> None:
        write_scenario_run(scenario, variant, result, metrics, out_dir if single else out_dir / variant.slug, single)

    try:
        outcome = run_scenario(scenario, overrides, progress=progress, on_run=write, against=against)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(f"the runs that finished are in {out_dir}/") from None
    if not single:
        write_scenario_summary(outcome, out_dir)
    mark_latest(out_dir)
    return outcome, out_dir


def analyze_to(
    overrides: Mapping[str, Any],
    gap_mm: float | None = None,
    retune: bool = False,
    out: Path | str | None = None,
    force: bool = False,
) -> tuple[dict[str, Any], str, Path]:
    """The linear analysis of a configuration, written to ``out`` (analysis.json and figures)."""
    from maglev.figures import analysis_figures
    from maglev.scenarios.eimc_tuning import most_stable_eimc
    from maglev.sim.analysis import analyze, format_analysis

    config = RunConfig().with_overrides(overrides)
    if retune and config.controller != "eimc":
        raise ConfigError("--retune re-tunes the EIMC's K2 and λ: use it with --controller eimc")
    result = analyze(config, gap_mm)
    summary = result.summary() | {"config": config.as_dict()}
    if retune:
        summary["retuned"] = most_stable_eimc(config, gap_mm)
    out_dir = fresh_out_dir("analyze", out, force)
    bode, sens = analysis_figures(result)
    save_figure_atomic(bode, out_dir / "bode.png", dpi=110)
    save_figure_atomic(sens, out_dir / "sensitivity.png", dpi=110)
    write_json_atomic(out_dir / "analysis.json", summary)
    mark_latest(out_dir)
    return summary, format_analysis(result, config, summary.get("retuned")), out_dir
