"""The report's numbers: every experiment, analysis and sweep it rests on, and nothing else.

Each function runs one part and returns JSON-ready numbers (plus the scenario results the
figures are drawn from); ``claims`` turns them into verdicts and ``render`` into markdown.
Controllers beyond the paper's (``lqr``, and any ``maglev report --controller``) join every
comparison: the regulatory and delay tests, the EIMC-against-PIV comparison, the analysis
table, the delay map and the Monte-Carlo mismatch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypedDict

import numpy as np

from maglev.scenarios import compare, delay, registry
from maglev.scenarios.eimc_tuning import most_stable_eimc, optimise_k2
from maglev.scenarios.scenario import ScenarioResult, quick, run_scenario
from maglev.scenarios.servo import predicted_error_m, tracking_windows
from maglev.scenarios.specs import current_loop_steps, piv_steps
from maglev.sim.analysis import analyze
from maglev.sim.build import design_plant
from maglev.sim.config import RunConfig
from maglev.sim.fields import nominal_params
from maglev.sim.status import RunStatus
from maglev.sweep import grid_points, make_executor, monte_carlo_points, run_sweep, sweep_points
from maglev.twin.params import PlantParams
from maglev.twin.quantities import select

#: the paper's own comparisons: EIMC (the scenarios' default) against PIV
PAPER = ("eimc", "piv")
#: controllers the report adds beyond the paper's
BEYOND = ("lqr", "mpc")
#: the paper's experiments, and which controllers each runs besides its own
AGAINST = {"servo": (), "regulatory": ("piv",), "delay": (), "compare": (), "imc-unstable": ()}
#: the paper's experiments every controller beyond it joins
COMPARED = ("regulatory", "delay", "compare")

#: the identification record of ``--quick`` [samples]: 8.2 s at 1 kHz, a quarter of the full
#: 2¹⁵; a stable loop's impulse response must fall below 1e-6 of its peak within it, so modes
#: slower than ln(10⁶)/8.2 s ≈ 1.7 rad/s count as not stable (the built-ins' slowest is 3 rad/s)
QUICK_IDENTIFICATION_SAMPLES = 2**13

Note = Callable[[str], None]


def _quiet(text: str) -> None:
    """A ``note`` that shows nothing."""


#: Monte-Carlo mismatch spread: (setting, ± fraction), ``twin.quantities``' randomisable rows
MISMATCH = {q.name: q.spread for q in select(randomisable=True)}


class ReportData(TypedDict, total=False):
    """Everything ``build_report`` measures, step by step (each key filled by one step)."""

    quick: bool
    requested: tuple[str, ...]
    controllers: tuple[str, ...]
    scenarios: dict[str, ScenarioResult]
    servo_prediction_mm: float
    specifications: dict[str, Any]
    analysis: list[dict[str, Any]]
    k2: dict[str, Any]
    delay_limits: dict[str, Any]
    delay_map: dict[str, Any]
    mismatch: dict[str, Any]


class _RunCounter:
    """``on_run`` for ``run_scenario`` that notes "k/n runs · the scenario's variant" as each ends."""

    def __init__(self, total: int, note: Note):
        self.total, self.done, self.note = total, 0, note

    def __call__(self, name: str):
        def on_run(variant, result, metrics) -> None:
            self.done += 1
            self.note(f"{self.done}/{self.total} runs · {name} {variant.label}")

        return on_run


def experiments(
    quick_mode: bool, extra: tuple[str, ...], progress: bool = False, note: Note = _quiet
) -> dict[str, ScenarioResult]:
    """Every scenario of the paper; the comparisons with ``extra`` controllers added."""
    plan = {}
    for name, against in AGAINST.items():
        scenario = registry.get(name)
        plan[name] = (quick(scenario) if quick_mode else scenario, against + (extra if name in COMPARED else ()))
    counter = _RunCounter(sum(len(s.configs(None, a)) for s, a in plan.values()), note)
    return {
        name: run_scenario(scenario, progress=progress, against=against, on_run=counter(name))
        for name, (scenario, against) in plan.items()
    }


def specifications(quick_mode: bool, extra: tuple[str, ...], note: Note = _quiet) -> dict:
    """Quanser's lab checks: the step scenario (raw edges, every controller; PIV slew-limited too),
    the current loop's step, and the linear predictions that explain them (``scenarios.specs``)."""
    step = registry.get("step")
    step = quick(step) if quick_mode else step
    piv = step.base.with_overrides({"controller": "piv"})
    slewed = {"controller": "piv", "slew_limit": True}
    current = registry.get("current-step")
    counter = _RunCounter(len(step.configs(None, extra)) + 1 + len(current.configs()), note)
    return {
        "step": run_scenario(step, progress=False, against=extra, on_run=counter("step")),
        "step_slew_limited": run_scenario(step, slewed, progress=False, on_run=counter("step, slew-limited")),
        "current_step": run_scenario(current, progress=False, on_run=counter("current-step")),
        "current_loop_linear": current_loop_steps(design_plant(piv.rate_hz)),
        "piv_linear": piv_steps(piv, 2 * step.base.square_amplitude_mm),
    }  # an edge spans ± the amplitude


def spectra(result: ScenarioResult) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The CPS of the tracking error of every run that kept the ball (Fig. 10)."""
    out = {}
    for variant, run_result, _ in result.runs:
        if run_result.outcome.status.ok:
            f, cps, _ = compare.error_spectrum(run_result)
            out[variant.label] = (f, cps)
    return out


def servo_prediction_mm(result: ScenarioResult) -> float:
    """The EIMC servo run's tracking peak-to-peak error that its linearised loop predicts [mm]."""
    _, run_result, _ = result.runs[0]
    _, tracking = tracking_windows(run_result)
    return float(np.ptp(predicted_error_m(run_result)[tracking]) * 1e3)


def analysis_rows(extra: tuple[str, ...], note: Note = _quiet):
    """``maglev analyze`` at the 9 mm set-point for each controller (the EIMC at both λ's):
    (rows of JSON numbers, the EIMC's Analysis for its figures)."""
    cases: list[tuple[str | None, dict[str, Any]]] = [
        ("EIMC, λ = 0.17 s", {"controller": "eimc", "controller.lambda_s": 0.17}),
        ("EIMC, λ = 0.2 s", {"controller": "eimc", "controller.lambda_s": 0.2}),
        ("PIV", {"controller": "piv"}),
    ]
    cases += [(None, {"controller": name}) for name in extra]
    rows, eimc = [], None
    for i, (label, overrides) in enumerate(cases):
        config = RunConfig().with_overrides(overrides)
        note(f"{i + 1}/{len(cases)} loops · {label or config.controller_label}")
        result = analyze(config)
        rows.append(result.summary() | {"label": label or config.controller_label, "controller": config.controller})
        if label == "EIMC, λ = 0.2 s":
            eimc = result
    return rows, eimc


def k2_comparison(quick_mode: bool) -> dict:
    """Eq. (17)'s H∞ optimum for K2 against the rule of eqs. (24)–(25), with the margins and
    the regulatory test of each."""
    search = optimise_k2(RunConfig())
    regulatory = registry.get("regulatory")
    if quick_mode:
        regulatory = quick(regulatory)
    out = {"search": search}
    for name in ("rule", "optimum"):
        values = search[name]
        overrides = {
            "controller.lambda_s": 0.2,
            "controller.k2_kc_A_per_m": values["kc_A_per_m"],
            "controller.k2_tau_s": values["tau_s"],
        }
        a = analyze(RunConfig().with_overrides(overrides))
        ((_, run_result, metrics),) = run_scenario(regulatory, overrides, progress=False).runs
        out[name] = values | {
            "phase_margin_deg": a.phase_margin_deg,
            "delay_margin_ms": a.delay_margin_ms,
            "gain_margin": a.gain_margin,
            "internally_stable": a.internally_stable,
            "regulatory_peak_deviation_mm": metrics["peak_deviation_mm"],
            "regulatory_iae_mm_s": metrics["iae_mm_s"],
            "regulatory_status": run_result.outcome.status.value,
        }
    return out


def delay_limits(base: RunConfig, extra: tuple[str, ...], search_iterations: int, note: Note = _quiet) -> dict:
    """The largest stable added delay of each controller's linearised loop (bisected:
    ``scenarios.delay.max_stable_delay_ms``), and the EIMC's most stable re-tuning of K2 and λ at
    20 and 30 ms; ``tried`` the delays each search evaluated, in its order, with their verdicts."""
    largest, tried = {}, {}
    names = PAPER + extra
    for i, name in enumerate(names):
        config = base.with_overrides({"controller": name})
        mine: list[dict[str, Any]] = []

        def on_try(delay_ms: float, stable: bool, label=config.controller_label, mine=mine, i=i) -> None:
            mine.append({"delay_ms": delay_ms, "stable": stable})
            verdict = "stable" if stable else "unstable"
            note(f"{i + 1}/{len(names)} controllers · {label}: {delay_ms:g} ms {verdict} ({len(mine)} loops)")

        largest[name] = delay.max_stable_delay_ms(config, on_try=on_try)
        tried[name] = mine
    note("the EIMC re-tuned at 20 and 30 ms")
    searches = {
        f"{d:g}": most_stable_eimc(base.with_overrides({"delay_ms": d}), max_iterations=search_iterations)
        for d in (20.0, 30.0)
    }
    return {"largest_stable_delay_ms": largest, "tried": tried, "retuned": searches, "setpoint_mm": base.setpoint_mm}


def _point_counter(total: int, what: str, note: Note):
    """``on_point`` for ``run_sweep`` that notes "k/n points · what" as each finishes."""
    done = [0]

    def on_point(index: int, rows: list[dict]) -> None:
        done[0] += 1
        note(f"{done[0]}/{total} points · {what}")

    return on_point


def delay_map(quick_mode: bool, extra: tuple[str, ...], batch: int | None = None, note: Note = _quiet) -> dict:
    """The delay × λ stability map of servo tracking, every controller, on local processes,
    ``batch`` points a task (None: ``maglev sweep --batch auto``'s choice)."""
    delays = [0.0, 4.0, 8.0, 12.0] if quick_mode else [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]
    grid: dict[str, list[Any]] = {
        "controller": list(PAPER + extra),
        "delay_ms": delays,
        "controller.lambda_s": [0.1, 0.2, 0.3],
    }
    base = {"duration_s": 4.0 if quick_mode else 10.0}
    points = sweep_points(registry.get("delay"), base, grid_points(grid))
    executor, _ = make_executor()
    on_point = _point_counter(len(points), "delay × λ", note)
    with executor:
        rows = run_sweep("delay", base, points, executor, progress=False, batch=batch, on_point=on_point)
    kept: dict[str, float] = {}
    for row in rows:
        if RunStatus(row["status"]).ok:
            kept[row["controller"]] = max(kept.get(row["controller"], 0.0), row["delay_ms"])
    return {
        "grid": grid,
        "base": base,
        "rows": rows,
        "largest_delay_kept_ms": {name: kept.get(name) for name in PAPER + extra},
    }


def mismatch(quick_mode: bool, extra: tuple[str, ...], batch: int | None = None, note: Note = _quiet) -> dict:
    """Monte-Carlo plant mismatch (controllers designed on the nominal model), every controller,
    ``batch`` points a task (None: automatic)."""
    draws = monte_carlo_points(6 if quick_mode else 24, MISMATCH, registry.get("servo").base, seed=0)
    points = [g | d for g in grid_points({"controller": list(PAPER + extra)}) for d in draws]
    executor, _ = make_executor()
    on_point = _point_counter(len(points), "Monte-Carlo plants", note)
    with executor:
        base = {"duration_s": 6.0 if quick_mode else 15.0}
        rows = run_sweep("servo", base, points, executor, progress=False, batch=batch, on_point=on_point)
    for row in rows:
        row["liftable"] = liftable(row)
    summary = {}
    for name in PAPER + extra:
        mine = [r for r in rows if r.get("controller") == name]
        rms = [r["tracking_rms_error_mm"] for r in mine if RunStatus(r["status"]).ok and r.get("tracking_rms_error_mm")]
        summary[name] = {
            "label": mine[0].get("controller_label", name) if mine else name,
            "runs": len(mine),
            "kept": sum(RunStatus(r["status"]).ok for r in mine),
            "liftable": sum(r["liftable"] for r in mine),
            "kept_unliftable": sum(RunStatus(r["status"]).ok and not r["liftable"] for r in mine),
            "median_rms_mm": float(np.median(rms)) if rms else None,
            "worst_rms_mm": float(np.max(rms)) if rms else None,
        }
    return {"spread": MISMATCH, "summary": summary, "rows": rows}


def liftable(row: dict) -> bool:
    """Whether the 24 V rail can lift this plant's ball off the post at all:
    I_c0(T_b) = T_b·√(2·M·g/K_m) ≤ V_max/(R_c + R_s)."""
    nominal = nominal_params()
    params = PlantParams(**(nominal.__dict__ | {k: row[k] for k in MISMATCH}))
    return params.can_lift_off
