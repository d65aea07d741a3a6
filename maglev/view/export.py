"""The standalone HTML replay: meshcat's own page (viewer, scene and animation inline) with an
overlay of the numbers and a strip chart, ``overlay.html`` (package data), fed the run's samples.

The overlay follows the animation's clock: at time t it shows the last frame at or before t
(gap, reference, current) and the last ``CHART_WINDOW_S`` of gap, reference and current.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np

from maglev.view.animation import FPS, frames

#: the strip chart of the HTML replay shows this much of the past [s]
CHART_WINDOW_S = 6.0
#: the overlay's file (in this package) and the placeholders it is filled through
OVERLAY_FILE = "overlay.html"
DATA, WINDOW = "__DATA__", "__WINDOW__"


def overlay_script() -> str:
    return resources.files("maglev.view").joinpath(OVERLAY_FILE).read_text(encoding="utf-8")


def overlay_data(result, fps: int = FPS) -> dict:
    """Time and numbers per animation frame, for the HTML overlay."""
    index = frames(result, fps)
    t = result.trace
    status = result.outcome.status.value
    return {
        "t": np.round(t["time_s"][index], 4).tolist(),
        "gap_mm": np.round(t["gap_m"][index] * 1e3, 4).tolist(),
        "ref_mm": np.round(t["ref_m"][index] * 1e3, 4).tolist(),
        "current_A": np.round(t["current_A"][index], 4).tolist(),
        "status": status,
        "t_end_s": result.outcome.t_end_s,
        "title": f"{result.controller_label} — {status}",
    }


def export_html(vis, result) -> str:
    """meshcat's standalone page (viewer, scene and animation inline), with the numbers overlay and
    a strip chart of gap, reference and current over the last ``CHART_WINDOW_S`` of the animation
    clock (the whole run, if it is shorter)."""
    html = vis.static_html()
    time_s = result.trace["time_s"]
    span_s = float(time_s[-1] - time_s[0]) if len(time_s) > 1 else 0.0
    window_s = min(CHART_WINDOW_S, span_s) if span_s > 0 else CHART_WINDOW_S  # a shorter run fills the chart
    overlay = overlay_script().replace(DATA, json.dumps(overlay_data(result))).replace(WINDOW, f"{window_s:g}")
    return html.replace("</body>", overlay + "</body>", 1)
