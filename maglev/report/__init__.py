"""``maglev report``: every scenario, the paper's figures, its claims against the twin, and every
controller beyond the paper on the same tests.

Writes into OUT (``--out``, or a fresh ``runs/report/<UTC time>/``; all or nothing,
``write_report``): ``results.md`` (the claims table and each section's numbers with units),
``results.json`` (every number) and ``figures/`` (Figs. 6–10 equivalents, the analysis, the
delay map).  Measuring (``measure``), judging (``claims``) and writing (``render``) are apart.
On a terminal a progress bar shows the step in progress, how many are done, the time it has
taken (its clock moves while a step works) and what the step is doing (its runs, loops and sweep
points counted).  A loop without ``linear_system()`` is identified once for all the steps that
ask for it (``sim.analysis.identifications``); ``--quick`` identifies on shorter records.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from maglev.figures import analysis_figures, cps_figure, scenario_figure
from maglev.outputs import OutputDir, save_figure_atomic, write_json_atomic, write_text_atomic
from maglev.report import claims as judge
from maglev.report import measure, render
from maglev.request import ReportRequest
from maglev.sim.analysis import identifications
from maglev.sweep.figure import map_figure

if TYPE_CHECKING:
    from maglev.report.measure import ReportData

STEPS = (
    "the paper's experiments",
    "Quanser's specifications",
    "linear analysis",
    "K2: the H∞ optimum",
    "delay limits and re-tuning",
    "delay × λ map",
    "Monte-Carlo mismatch",
    "figures and results",
)


def write_report(
    out: Path | str | None = None,
    *,
    force: bool = False,
    quick_mode: bool = False,
    progress: bool = True,
    controllers: Sequence[str] = (),
) -> Path:
    """``maglev report``: :func:`build_report` into ``out`` (default: a fresh
    ``runs/report/<UTC time>/``), all or nothing (``maglev.outputs.OutputDir``); a non-empty
    ``out`` only with ``force``.  The arguments are checked once, as a ``ReportRequest``
    (``maglev.request``), before a directory is claimed.  Returns the final ``results.md``."""
    request = ReportRequest.of(out_dir=out, force=force, quick=quick_mode, progress=progress, controllers=controllers)
    output = OutputDir.claim("report", request.out_dir, force=request.force)
    with output as staging:
        written = build_report(
            staging, quick_mode=request.quick, progress=request.progress, controllers=request.controllers
        )
    return output.path / written.relative_to(staging)


def build_report(out_dir: Path, quick_mode: bool = False, progress: bool = True, controllers=()) -> Path:
    """Run everything, write figures, results.json and results.md into ``out_dir``.

    ``controllers``: names (or ``module:attr``) added beyond the paper's EIMC and PIV, besides
    the built-in ``lqr`` (checked by ``write_report``'s request; here a bad one fails where it
    is first designed)."""
    requested = tuple(dict.fromkeys(controllers))
    extra = tuple(dict.fromkeys(measure.BEYOND + requested))
    data: ReportData = {"quick": quick_mode, "requested": requested, "controllers": measure.PAPER + extra}
    samples = measure.QUICK_IDENTIFICATION_SAMPLES if quick_mode else None
    with _steps(progress) as step, identifications(samples):
        note = step.note
        step()
        data["scenarios"] = measure.experiments(quick_mode, extra, note=note)
        data["servo_prediction_mm"] = measure.servo_prediction_mm(data["scenarios"]["servo"])
        step()
        data["specifications"] = measure.specifications(quick_mode, extra, note=note)
        step()
        data["analysis"], eimc_analysis = measure.analysis_rows(extra, note=note)
        step()
        data["k2"] = measure.k2_comparison(quick_mode)
        step()
        base = data["scenarios"]["delay"].runs[0][1].config.with_overrides({"delay_ms": 0.0})
        data["delay_limits"] = measure.delay_limits(base, extra, search_iterations=60 if quick_mode else 200, note=note)
        step()
        data["delay_map"] = measure.delay_map(quick_mode, extra, note=note)
        step()
        data["mismatch"] = measure.mismatch(quick_mode, extra, note=note)
        step()
        claims = judge.paper_claims(data)
        table = judge.comparison_table(data)
        verdicts = judge.beyond_verdicts(table)
        specs = judge.spec_claims(data["specifications"])
        _figures(Path(out_dir) / "figures", data, eimc_analysis)
        write_json_atomic(Path(out_dir) / "results.json", _json(data, claims, table, verdicts, specs))
        path = Path(out_dir) / "results.md"
        write_text_atomic(path, render.markdown(data, claims, table, verdicts, specs))
    return path


def _figures(figures: Path, data: ReportData, eimc_analysis) -> None:
    for name, result in data["scenarios"].items():
        fig = scenario_figure(result.scenario.title, result.runs)
        save_figure_atomic(fig, figures / render.FIGURES[name], dpi=110)
    spectra = measure.spectra(data["scenarios"]["compare"])
    if spectra:
        save_figure_atomic(
            cps_figure("Cumulative power spectrum of the tracking error (paper Fig. 10)", spectra),
            figures / "fig10_cps.png",
            dpi=110,
        )
    step = data["specifications"]["step"]
    save_figure_atomic(scenario_figure(step.scenario.title, step.runs), figures / "fig_step.png", dpi=110)
    bode, sens = analysis_figures(eimc_analysis)
    save_figure_atomic(bode, figures / "analysis_bode_eimc.png", dpi=110)
    save_figure_atomic(sens, figures / "analysis_sensitivity_eimc.png", dpi=110)
    save_figure_atomic(
        map_figure(
            data["delay_map"]["rows"],
            ["delay_ms", "controller.lambda_s", "controller"],
            "Servo tracking with added delay: RMS error, and where the ball is lost",
        ),
        figures / "map_delay_lambda.png",
        dpi=110,
    )


def _json(data: ReportData, claims: list, table: list, verdicts: list, specs: list) -> dict:
    s = data["specifications"]
    return {
        "quick": data["quick"],
        "controllers": list(data["controllers"]),
        "claims": claims,
        "specifications": {
            "claims": specs,
            "current_loop_linear": s["current_loop_linear"],
            "piv_linear": s["piv_linear"],
            "scenarios": {key: s[key].metrics_payload() for key in ("step", "step_slew_limited", "current_step")},
        },
        "beyond_the_paper": {"table": table, "verdicts": verdicts},
        "analysis": data["analysis"],
        "k2": data["k2"],
        "delay_limits": data["delay_limits"],
        "sweep": data["delay_map"] | {"mismatch": data["mismatch"]},
        "servo_prediction_mm": data["servo_prediction_mm"],
        "scenarios": {name: result.metrics_payload() for name, result in data["scenarios"].items()},
    }


class _steps:
    """A context whose call marks the next of ``STEPS`` as in progress and whose ``note(text)``
    says what that step is doing (a tqdm bar on stderr, redrawn every second so that its clock
    moves while a step works)."""

    REDRAW_S = 1.0

    def __init__(self, enabled: bool):
        self.enabled, self.bar, self.index = enabled, None, -1
        self._stop = threading.Event()
        self._redraw: threading.Thread | None = None

    def __enter__(self):
        if self.enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=len(STEPS),
                unit="step",
                leave=False,
                file=sys.stderr,
                bar_format="report: {n_fmt}/{total_fmt} {bar} {elapsed} · {desc}",
            )
            self._redraw = threading.Thread(target=self._keep_redrawing, name="report-progress", daemon=True)
            self._redraw.start()
        return self

    def _keep_redrawing(self) -> None:
        while not self._stop.wait(self.REDRAW_S):
            if self.bar is not None:
                self.bar.refresh()

    def __call__(self) -> None:
        self.index += 1
        if self.bar is not None:
            if self.index:
                self.bar.update(1)
            self.bar.set_description_str(STEPS[self.index])

    def note(self, text: str) -> None:
        """What the step in progress is doing now (``STEPS[i] · text``)."""
        if self.bar is not None:
            self.bar.set_description_str(f"{STEPS[self.index]} · {text}")

    def __exit__(self, *exc):
        self._stop.set()
        if self._redraw is not None:
            self._redraw.join()
        if self.bar is not None:
            self.bar.close()
        return False
