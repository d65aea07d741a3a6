"""Step responses (Quanser's lab check): a square-wave set-point, EIMC against PIV.

The reference steps between 6 mm ± 1 mm every 2 s (period 4 s), the ball starting levitating
in equilibrium at 7 mm; ``--set slew_limit=true`` applies Quanser's 5 mm/s slew limit to the
edges.  The design specifications these are checked against: PIV 5 % overshoot and 0.3 s
settling (``docs/plant.md``), and the twin's linearised loop predicts what they become.

Metrics, per edge on the true gap x_b, normalised to the step: p(t) = (x_b − r_before)/(r_after
− r_before); up edges (the gap shrinks, the ball rises) and down edges apart, averaged:

    overshoot [%] = 100·max(0, max p − 1),   peak time = t(max p) − t_edge,
    rise time = t(p ≥ 0.9) − t(p ≥ 0.1),     2 % settling = the last time |p − 1| > 0.02, from t_edge,
    steady error [mm] = mean(r − x_b) over the edge's last 10 %,

and over the whole run the peak current [A] and whether the command left 0–3 A or the voltage
reached the rail.  An edge the response does not settle in has no settling time.
"""

from __future__ import annotations

import numpy as np

from maglev.scenarios.metrics import edge_response, saturation_times_s
from maglev.scenarios.scenario import Scenario, Variant
from maglev.sim.config import RunConfig
from maglev.sim.references import step_edges
from maglev.sim.runner import RunResult, finite_or_none


def edges(result: RunResult, y: np.ndarray | None = None) -> list[dict]:
    """Every complete edge of the run's square wave, on the true gap (or on ``y``)."""
    t, target = result.trace["time_s"], result.target_m[: len(result.trace)]
    y = result.trace["gap_m"] if y is None else y
    marks = step_edges(t, target) + [(len(t), 0.0)]
    out = []
    for (start, size), (stop, _) in zip(marks, marks[1:]):
        if stop - start < 10:
            continue
        after = float(target[start])
        out.append(edge_response(t[start:stop], y[start:stop], after - size, after, float(t[start])))
    return out


def summary(per_edge: list[dict]) -> dict:
    """The up and the down edges' metrics, averaged (None where an edge did not settle)."""
    out = {}
    for direction in ("up", "down"):
        mine = [e for e in per_edge if e["direction"] == direction]
        for key in ("overshoot_pct", "peak_time_s", "rise_time_s", "settling_time_s", "steady_error_mm"):
            values = [e[key] for e in mine]
            out[f"{direction}_{key}"] = finite_or_none(np.mean(values)) if values and None not in values else None
    return out


def step_metrics(result: RunResult) -> dict:
    per_edge = edges(result) if result.outcome.status.ok else []
    current_s, voltage_s = saturation_times_s(
        result.trace["current_cmd_A"], result.trace["voltage_V"], result.voltage_limit_V, result.dt
    )
    return summary(per_edge) | {
        "edges": len(per_edge),
        "peak_current_A": finite_or_none(np.max(result.trace["current_A"])) if len(result.trace) else None,
        "command_saturated": current_s > 0,
        "voltage_saturated": voltage_s > 0,
        "per_edge": per_edge,
    }


SCENARIO = Scenario(
    name="step",
    title="Step responses: a ±1 mm square wave about 6 mm (Quanser's lab check)",
    description=__doc__.strip(),
    base=RunConfig(
        reference="square",
        setpoint_mm=6.0,
        square_amplitude_mm=1.0,
        square_period_s=4.0,
        slew_limit=False,
        initial="levitating",
        duration_s=12.0,
    ),
    metrics=step_metrics,
    variants=(Variant("EIMC", "eimc", {"controller": "eimc"}), Variant("PIV", "piv", {"controller": "piv"})),
    quick={"duration_s": 8.0},
)
