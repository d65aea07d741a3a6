"""The twin from Python: one function per command, with the command's semantics and a typed result.

    import maglev

    result = maglev.run("servo", controller="piv", duration_s=10)
    result.status                       # "ok", or how the ball was lost
    result.metrics["tracking_rms_error_mm"]
    "gap_m" in result.trace             # the trace: named columns, SI units
    result.trace["gap_m"]               # a NumPy array, one value per control sample
    result["PIV"]                       # a run by its label, when there are several

Functions (every option is keyword-only; a bad value raises :class:`ConfigError` naming the
argument or the setting, the value and what is allowed):

- :func:`run` (``maglev run``) → :class:`ScenarioRuns` of :class:`Run`: ``controller=`` is a
  registered name, ``module:attr``, a class or factory of ``(params, plant)``, or a ready
  object; ``against=[...]`` adds runs of other controllers.  Objects are kept by identity:
  two objects give two runs, each stepping its own object.  Any other keyword is a run setting
  (``maglev config --schema``), ``controller_params={...}`` the controller's own.  With
  ``out_dir`` the runs are also written there as ``maglev run`` writes them (a non-empty
  directory only with ``force=True``).
- :func:`analyze` (``maglev analyze``) → :class:`AnalysisResult`: poles, margins, sensitivities.
- :func:`design` (``maglev design``) → :class:`Design`: a controller's designed gains.
- :func:`linearize` (``maglev linearize``) → :class:`LinearizationResult`.
- :func:`sweep_scenario` (``maglev sweep``) → :class:`Sweep`: the rows of a grid or
  Monte-Carlo sweep.  (``maglev.sweep`` is the module that runs sweeps, hence the name.)
- :func:`calibrate_recording` (``maglev calibrate``): the fitted constants, written to a
  directory.  (``maglev.calibrate`` is the calibration package.)

Each builds its command's typed request from its keywords (``maglev.request``: ``RunRequest``,
``AnalyzeRequest``, ``DesignRequest``, ``LinearizeRequest``; ``maglev.sweep.SweepRequest``,
``maglev.calibrate.command.CalibrateRequest``) and calls the very function the command calls with it
(``execute_run``, ``execute_analyze``, ``execute_design``, ``execute_linearize``,
``execute_calibrate``, ``maglev.sweep.execute``), so the two check the same
things the same way; an error names the keyword (``grid=``) where the command names its option
(``--grid``).  A new option is a field of the request, a keyword here, and its text parsed in
the command's module.  Each checks everything before it writes anything; an output directory
is written all or nothing (``maglev.outputs.OutputDir``).  Nothing here prints.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from maglev.outputs import OutputDir, save_figure_atomic, write_json_atomic, write_scenario_run, write_scenario_summary
from maglev.request import DESIGNED, AnalyzeRequest, DesignRequest, FieldError, LinearizeRequest, RunRequest
from maglev.scenarios import registry as scenarios
from maglev.scenarios.scenario import ScenarioResult, Variant, run_scenario
from maglev.sim import registry as controllers
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.loop import Trace
from maglev.sim.registry import ControllerLike
from maglev.sim.runner import RunResult
from maglev.sim.status import RunStatus

if TYPE_CHECKING:
    from maglev.calibrate.command import CalibrateRequest
    from maglev.calibrate.fit import Calibration

__all__ = [
    "AnalysisResult",
    "Columns",
    "Design",
    "LinearizationResult",
    "Run",
    "ScenarioRuns",
    "Sweep",
    "analyze",
    "calibrate_recording",
    "design",
    "linearize",
    "run",
    "scenario_result",
    "sweep_scenario",
]


# ---- the result of a run ---------------------------------------------------------------------
class Columns(Mapping[str, np.ndarray]):
    """A run's trace: a read-only mapping of column name (unit in the name) → one value per
    control sample; ``len(columns)`` is the number of columns, :attr:`samples` of samples."""

    def __init__(self, columns: Mapping[str, np.ndarray]):
        self._columns = dict(columns)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._columns[name]
        except KeyError:
            raise KeyError(f"no trace column {name!r}; the columns: {', '.join(self._columns)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns)

    def __len__(self) -> int:
        return len(self._columns)

    @property
    def samples(self) -> int:
        return len(self._columns["time_s"]) if "time_s" in self._columns else 0

    def __repr__(self) -> str:
        return f"Columns({', '.join(self._columns)}; {self.samples} samples)"


@dataclass(frozen=True)
class Run:
    """One run of a scenario: its label, how it ended (``status``, at ``t_end_s`` [s], with
    ``message`` and a controller's ``error``), its metrics (unit in each name), its trace (SI
    units) and its settings.  ``result`` is the full record (``maglev.sim.runner.RunResult``)."""

    label: str
    status: RunStatus
    t_end_s: float
    metrics: Mapping[str, Any]
    trace: Columns
    config: RunConfig
    message: str = ""
    error: Mapping[str, str] | None = None
    result: RunResult | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """The ball was kept and the controller answered (``RunStatus.ok``)."""
        return self.status.ok


@dataclass(frozen=True)
class ScenarioRuns:
    """Every run of a scenario; ``status``, ``metrics`` and ``trace`` are the first run's,
    ``combined`` the metrics that compare them, ``out_dir`` where they were written (or None)."""

    scenario: str
    runs: tuple[Run, ...]
    combined: Mapping[str, Any]
    out_dir: Path | None = None

    @property
    def status(self) -> RunStatus:
        return self.runs[0].status

    @property
    def metrics(self) -> Mapping[str, Any]:
        return self.runs[0].metrics

    @property
    def trace(self) -> Columns:
        return self.runs[0].trace

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(r.label for r in self.runs)

    def __getitem__(self, label: str) -> Run:
        """The run labelled ``label`` (``result["PIV"]``)."""
        for run_ in self.runs:
            if run_.label == label:
                return run_
        raise KeyError(f"no run labelled {label!r}; the runs: {', '.join(self.labels)}")

    def __len__(self) -> int:
        return len(self.runs)


def _trace_columns(trace: Trace) -> Columns:
    return Columns(trace.columns)


def typed(outcome: ScenarioResult, out_dir: Path | None = None) -> ScenarioRuns:
    """A scenario's result as :class:`ScenarioRuns` (a run is labelled by its variant, or by its
    controller when it is the only one)."""
    runs = tuple(
        Run(
            label=variant.label if len(outcome.runs) > 1 else result.controller_label,
            status=result.outcome.status,
            t_end_s=result.outcome.t_end_s,
            metrics=metrics,
            trace=_trace_columns(result.trace),
            config=result.config,
            message=result.outcome.message,
            error=result.outcome.error,
            result=result,
        )
        for variant, result, metrics in outcome.runs
    )
    return ScenarioRuns(outcome.scenario.name, runs, outcome.combined, out_dir)


# ---- run -------------------------------------------------------------------------------------
def settings(
    controller: ControllerLike | None = None, controller_params: Mapping[str, Any] | None = None, **values: Any
) -> dict[str, Any]:
    """Keyword settings as overrides: ``controller`` may be a name, ``module:attr``, a class or
    factory of (params, plant), or a ready controller object; ``controller_params`` its
    parameters."""
    overrides = dict(values)
    if controller is not None:
        overrides["controller"] = controllers.as_ref(controller)
    if controller_params is not None and not isinstance(controller_params, Mapping):
        raise FieldError("controller_params", "must be a mapping of the controller's parameters", controller_params)
    if controller_params:
        overrides["controller_params"] = dict(controller_params)
    return overrides


def run(
    scenario: str = "servo",
    controller: ControllerLike | None = None,
    *,
    against: Iterable[ControllerLike] = (),
    out_dir: Path | str | None = None,
    force: bool = False,
    progress: bool = False,
    controller_params: Mapping[str, Any] | None = None,
    **values: Any,
) -> ScenarioRuns:
    """Run a scenario with any controller (``maglev run``); its typed runs and metrics.

    ``maglev.run("servo", controller=MyController, duration_s=10)``; ``against=["piv"]`` adds
    those controllers' runs; with ``out_dir`` the runs are written there as ``maglev run``
    writes them (refused if it is not empty, unless ``force=True``).
    """
    request = RunRequest.of(
        scenario=scenario,
        settings=settings(controller, controller_params, **values),
        against=against,
        write=out_dir is not None,
        out_dir=out_dir,
        force=force,
        progress=progress,
    )
    return typed(*execute_run(request))


def scenario_result(
    scenario: str = "servo",
    controller: ControllerLike | None = None,
    *,
    against: Iterable[ControllerLike] = (),
    controller_params: Mapping[str, Any] | None = None,
    **values: Any,
) -> ScenarioRuns:
    """:func:`run` without files (the ``maglev_scenario`` fixture)."""
    return run(scenario, controller, against=against, controller_params=controller_params, **values)


def execute_run(request: RunRequest) -> tuple[ScenarioResult, Path | None]:
    """``maglev run``'s one path, the command's and :func:`run`'s: every run of the request's
    scenario, and (``write``) every run written into ``out_dir`` (default: a fresh
    ``runs/run/<scenario>/<UTC time>/``), all or nothing; an ``out_dir`` that is not empty
    needs ``force``.  Every setting is checked before a directory is made."""
    scenario = scenarios.get(request.scenario)
    configs = scenario.configs(request.settings, request.against)
    if not request.write:
        return run_scenario(scenario, request.settings, progress=request.progress, against=request.against), None
    output = OutputDir.claim("run", request.out_dir, scenario=scenario.name, force=request.force)
    single = len(configs) == 1
    try:
        with output as staging:

            def write(variant: Variant, result: RunResult, metrics: dict[str, Any]) -> None:
                write_scenario_run(
                    scenario, variant, result, metrics, staging if single else staging / variant.slug, single
                )

            outcome = run_scenario(
                scenario, request.settings, progress=request.progress, on_run=write, against=request.against
            )
            if not single:
                write_scenario_summary(outcome, staging)
    except KeyboardInterrupt:
        raise KeyboardInterrupt("nothing was written") from None
    return outcome, output.path


def run_scenario_to(
    name: str,
    overrides: Mapping[str, Any],
    out: Path | str | None,
    force: bool = False,
    progress: bool = True,
    against: Sequence[str] = (),
) -> tuple[ScenarioResult, Path]:
    """:func:`execute_run` of these, written (the tests' shorthand)."""
    request = RunRequest.of(
        scenario=name, settings=dict(overrides), against=list(against), out_dir=out, force=force, progress=progress
    )
    outcome, path = execute_run(request)
    assert path is not None  # written: a request's write is true by default
    return outcome, path


# ---- analyze -------------------------------------------------------------------------------
@dataclass(frozen=True)
class AnalysisResult:
    """``maglev analyze``: ``summary`` (what analysis.json holds: poles, margins, H∞ cost, the
    settings, and ``retuned`` if asked), ``text`` (what the command prints), ``out_dir``."""

    summary: Mapping[str, Any]
    text: str
    out_dir: Path | None = None


def analyze(
    *,
    controller: ControllerLike | None = None,
    controller_params: Mapping[str, Any] | None = None,
    gap_mm: float | str | None = None,
    retune: bool = False,
    out_dir: Path | str | None = None,
    force: bool = False,
    **values: Any,
) -> AnalysisResult:
    """The closed loop linearised at ``gap_mm`` (default: the 9 mm set-point): poles, margins
    at the plant input, the sensitivities and eq. (17)'s H∞ cost; ``retune`` (EIMC only) adds
    the most stable K2 and λ.  With ``out_dir`` writes analysis.json, bode.png and
    sensitivity.png there."""
    request = AnalyzeRequest.of(
        settings=settings(controller, controller_params, **values),
        gap_mm=gap_mm,
        retune=retune,
        write=out_dir is not None,
        out_dir=out_dir,
        force=force,
    )
    return execute_analyze(request)


def execute_analyze(request: AnalyzeRequest) -> AnalysisResult:
    """``maglev analyze``'s one path, the command's and :func:`analyze`'s."""
    from maglev.scenarios.eimc_tuning import most_stable_eimc
    from maglev.sim.analysis import analyze as analyze_loop
    from maglev.sim.analysis import format_analysis

    config = RunConfig().with_overrides(request.settings)
    if request.retune and config.controller != "eimc":
        raise FieldError("retune", "re-tunes the EIMC's K2 and λ: use it with the eimc controller")
    output = OutputDir.claim("analyze", request.out_dir, force=request.force) if request.write else None
    gap = request.gap_mm
    result = analyze_loop(config, gap)
    summary = result.summary() | {"config": config.as_dict()}
    if request.retune:
        summary["retuned"] = most_stable_eimc(config, gap)
    text = format_analysis(result, config, summary.get("retuned"))
    if output is None:
        return AnalysisResult(summary, text)
    from maglev.figures import analysis_figures

    with output as staging:
        bode, sens = analysis_figures(result)
        save_figure_atomic(bode, staging / "bode.png", dpi=110)
        save_figure_atomic(sens, staging / "sensitivity.png", dpi=110)
        write_json_atomic(staging / "analysis.json", summary)
    return AnalysisResult(summary, text, output.path)


# ---- design and linearize --------------------------------------------------------------------
@dataclass(frozen=True)
class Design:
    """``maglev design``: a controller's designed gains at ``rate_hz`` [Hz] (period ``dt_s``):
    ``gains`` (what ``--json`` prints, the discrete blocks under ``discrete``) and ``rows``
    (name, value, unit), the table the command prints."""

    controller: str
    rate_hz: float
    dt_s: float
    gains: Mapping[str, Any]
    rows: tuple[tuple[str, float, str], ...]

    def as_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "rate_hz": self.rate_hz, "dt_s": self.dt_s} | dict(self.gains)


def design(
    which: str = "eimc",
    *,
    rate_hz: float | str = 1000.0,
    controller_params: Mapping[str, Any] | None = None,
    **params: Any,
) -> Design:
    """The gains ``which`` (eimc, piv, lqr, current, or any controller with ``describe()``)
    designs at ``rate_hz``; ``params`` (``lambda_s=0.17``) and ``controller_params`` are the
    controller's own parameters, as text or values."""
    if controller_params is not None and not isinstance(controller_params, Mapping):
        raise FieldError("controller_params", "must be a mapping of the controller's parameters", controller_params)
    return execute_design(
        DesignRequest.of(which=which, rate_hz=rate_hz, params={**(controller_params or {}), **params})
    )


def execute_design(request: DesignRequest) -> Design:
    """``maglev design``'s one path, the command's and :func:`design`'s."""
    from maglev.sim.build import build_controller, design_plant

    plant, which = design_plant(request.rate_hz), request.which
    if which == "current":
        if request.params:
            raise FieldError("params", "design current takes no parameters", sorted(request.params))
        gains, rows = plant.current_loop().design.describe()
    else:
        overrides = {"controller": which} | {f"controller.{k}": v for k, v in request.params.items()}
        config = RunConfig(rate_hz=plant.rate_hz).with_overrides(overrides)
        controller = build_controller(config, plant)
        if not hasattr(controller, "describe"):
            raise ConfigError(
                f"controller {which!r}: it describes no design (no describe()); the built-ins that do: "
                f"{', '.join(DESIGNED)}"
            )
        gains, rows = controller.describe()
    return Design(which, plant.rate_hz, plant.dt, gains, tuple(rows))


@dataclass(frozen=True)
class LinearizationResult:
    """``maglev linearize``: the twin linearised at ``gap_mm`` [mm]; ``chain`` the current-command
    → gap model a controller drives (at ``rate_hz``) instead of the ball's own model against
    eq. (31)/(32).  ``data`` is what ``--json`` prints, ``text`` the table."""

    gap_mm: float
    chain: bool
    rate_hz: float | None
    data: Mapping[str, Any]
    text: str


def linearize(
    *,
    gap_mm: float | str = 6.0,
    chain: bool = False,
    rate_hz: float | str = 1000.0,
    plant: Mapping[str, Any] | None = None,
) -> LinearizationResult:
    """The twin linearised by ``mjd_transitionFD`` at ``gap_mm`` (default 6 mm, eq. 32) against
    eq. (31)/(32); ``chain``: the current-command → gap model at ``rate_hz``.  ``plant``: the
    plant's constants and ladder terms, as run settings (``{"force_gap_offset_mm": 0.3}``)."""
    return execute_linearize(LinearizeRequest.of(gap_mm=gap_mm, chain=chain, rate_hz=rate_hz, plant=plant or {}))


def execute_linearize(request: LinearizeRequest) -> LinearizationResult:
    """``maglev linearize``'s one path, the command's and :func:`linearize`'s."""
    from maglev.sim.config import RunConfig
    from maglev.twin import Plant, PlantParams, load_model

    gap = request.gap_mm
    model = load_model(**RunConfig().with_overrides(request.plant).plant_overrides()) if request.plant else None
    if request.chain:
        from maglev.sim.build import DesignPlant, design_plant, format_chain

        rate = request.rate_hz
        chain = (
            design_plant(rate) if model is None else DesignPlant(PlantParams.from_model(model), 1.0 / rate, 0.0, model)
        )
        description = chain.describe_chain(gap * 1e-3)
        return LinearizationResult(gap, True, rate, description, format_chain(description))
    from maglev.twin.linearize import comparison, format_comparison

    result = comparison(Plant(model=model), gap * 1e-3)
    return LinearizationResult(gap, False, None, result, format_comparison(result))


# ---- sweep and calibrate: the owning packages' functions -------------------------------------
@dataclass(frozen=True)
class Sweep:
    """``maglev sweep``'s rows, one per run (its point's settings, status and metrics), and
    where they were written (``out_dir``, or None)."""

    scenario: str
    rows: tuple[Mapping[str, Any], ...]
    out_dir: Path | None = None


def sweep_scenario(
    scenario: str,
    *,
    grid: Mapping[str, Sequence[Any]] | None = None,
    vary: Mapping[str, float] | None = None,
    monte_carlo: int | None = None,
    sweep_seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    controller: str | None = None,
    batch: int | str | None = None,
    dask: str | None = None,
    out_dir: Path | str | None = None,
    force: bool = False,
    **values: Any,
) -> Sweep:
    """Run ``scenario`` at every combination of ``grid`` ({setting: values}) and, with
    ``monte_carlo`` N, at N draws of each ``vary`` setting within ±P % ({setting: P}), in
    ``workers`` processes or on the Dask scheduler at ``dask`` (a controller by name or
    module:attr, as workers import it), ``batch`` points a task run as one batch (None or
    "auto": ``maglev sweep``'s ``--batch auto``; the rows are the same).  The request is
    ``maglev sweep``'s (``maglev.sweep.SweepRequest``), checked the same way before anything
    runs: at most ``maglev.sweep.MAX_POINTS`` points, a seed ≥ 0, N ≥ 1.  With ``out_dir`` the
    sweep is also written there as ``maglev sweep`` writes it; else nothing is written."""
    from maglev import sweep as engine

    if grid is not None and not isinstance(grid, Mapping):
        raise FieldError("grid", "must be a mapping of setting → values", grid)
    if vary is not None and not isinstance(vary, Mapping):
        raise FieldError("vary", "must be a mapping of setting → ±P %", vary)
    request = engine.SweepRequest.of(
        scenario=scenario,
        settings=settings(controller, None, **values),
        grid={k: _values(k, vs) for k, vs in (grid or {}).items()},
        vary=dict(vary or {}),
        monte_carlo=monte_carlo,
        sweep_seed=sweep_seed,
        workers=workers,
        batch=batch,
        dask=dask,
        out_dir=out_dir,
        force=force,
        progress=progress,
    )
    outcome = engine.execute(request, write=out_dir is not None)
    return Sweep(outcome.planned.scenario.name, tuple(outcome.rows), outcome.path)


def _values(key: str, values: Any) -> list[Any]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise FieldError("grid", "each setting's values must be a list", {key: values})
    return list(values)


def calibrate_recording(
    recording: Path | str,
    *,
    out_dir: Path | str | None = None,
    force: bool = False,
    fit: Sequence[str] | None = None,
    fixed: Mapping[str, float | str] | None = None,
    columns: Mapping[str, str | int] | None = None,
    rate_hz: float | str | None = None,
    mat_variable: str | None = None,
    progress: bool = False,
) -> tuple[Calibration, Path]:
    """``maglev calibrate``: fit the plant's constants to a recording, written to ``out_dir``
    (default a fresh ``runs/calibrate/<time>/``); the calibration and where it went.  ``fit``:
    a list of names (``["km", "inductance_H"]``); ``fixed``: {name: value in its unit};
    ``columns``: {our column: the file's column, or a .mat row, ``"I_mA*0.001"`` to scale}.
    The request is ``maglev calibrate``'s (``maglev.calibrate.command.CalibrateRequest``), checked
    the same way."""
    from maglev.calibrate.command import CalibrateRequest

    request = CalibrateRequest.of(
        recording=recording,
        out_dir=out_dir,
        force=force,
        fit=fit,
        fixed=fixed,
        columns=columns,
        rate_hz=rate_hz,
        mat_variable=mat_variable,
        progress=progress,
    )
    return execute_calibrate(request)


def execute_calibrate(request: CalibrateRequest) -> tuple[Calibration, Path]:
    """``maglev calibrate``'s one path, the command's and :func:`calibrate_recording`'s: the
    output directory claimed (refused before any work if it cannot be written), the recording
    loaded and fitted, and the results written all or nothing."""
    from maglev.calibrate import calibrate_command

    output = OutputDir.claim("calibrate", request.out_dir, force=request.force)
    try:
        calibration = calibrate_command(
            request.recording,
            output,
            fit=request.fit,
            column_map=request.columns or None,
            rate_hz=request.rate_hz,
            progress=request.progress,
            fixed=request.fixed,
            mat_variable=request.mat_variable,
        )
    except FieldError as error:  # the map against the file: the library's column_map is the request's columns
        if error.field != "column_map":
            raise
        raise FieldError("columns", error.detail, error.value, key=error.key) from None
    return calibration, output.path
