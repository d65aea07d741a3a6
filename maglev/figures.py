"""Every figure the application draws: labelled axes with units, one panel per signal.

Each is a :class:`matplotlib.figure.Figure` on its own Agg canvas (:func:`new_figure`), never
pyplot's global figure manager: a figure is freed with its last reference, so a long-running
process (a sweep, a server, a notebook) that draws thousands holds none of them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def new_figure(**kwargs: Any) -> Figure:
    """A figure with its own Agg canvas (``Figure(**kwargs)``), outside pyplot's state."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def scenario_figure(title: str, runs) -> Figure:
    """Gap and reference [mm], coil current [A], coil voltage [V] and tracking error [mm] against
    time [s], for ``runs`` of (variant, result, metrics).  A dotted line marks where the tracking
    metrics start (``tracking_starts_s``) and where a ball was lost; the voltage panel shows the
    amplifier's rail, where ``voltage_saturation_s`` is counted."""
    fig = new_figure(figsize=(9, 9.5))
    ax_gap, ax_cur, ax_volt, ax_err = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1, 1, 1]})
    panels = (ax_gap, ax_cur, ax_volt, ax_err)
    for index, (variant, result, metrics) in enumerate(runs):
        t = result.trace["time_s"]
        color = f"C{index}"
        label = variant.label if len(runs) > 1 else result.controller_label
        if index == 0 or len({r.config.reference for _, r, _ in runs}) > 1:
            ax_gap.plot(t, result.trace["ref_m"] * 1e3, color="k", lw=0.8, ls="--", label="reference r")
        ax_gap.plot(t, result.trace["gap_m"] * 1e3, color=color, lw=1.0, label=f"gap x_b ({label})")
        ax_cur.plot(t, result.trace["current_A"], color=color, lw=0.8, label=label)
        ax_volt.plot(t, result.trace["voltage_V"], color=color, lw=0.6, label=label)
        ax_err.plot(t, result.error_m * 1e3, color=color, lw=0.8, label=label)
        start = metrics.get("tracking_starts_s")
        if start is not None and index == 0:
            for ax in panels:
                ax.axvline(start, color="0.4", ls=(0, (1, 2)), lw=1.0)
            ax_err.annotate(
                "tracking metrics from here",
                (start, 0),
                fontsize=8,
                color="0.3",
                xytext=(4, 4),
                textcoords="offset points",
            )
        if not result.outcome.status.ok:
            for ax in panels:
                ax.axvline(result.outcome.t_end_s, color=color, ls=":", lw=1.0)
            ax_gap.annotate(
                f"{result.outcome.status.value} at {result.outcome.t_end_s:.3f} s",
                (result.outcome.t_end_s, result.trace["gap_m"][-1] * 1e3 if len(result.trace) else 0.0),
                color=color,
                fontsize=8,
                xytext=(5, 5),
                textcoords="offset points",
            )
    rail = runs[0][1].voltage_limit_V
    for level in (-rail, rail):
        ax_volt.axhline(level, color="r", lw=0.6, ls="--")
    ax_volt.annotate(
        f"amplifier rail ±{rail:g} V", (0, -rail), fontsize=8, color="r", xytext=(2, 3), textcoords="offset points"
    )
    ax_gap.set_ylabel("gap x_b [mm]")
    ax_gap.invert_yaxis()  # smaller gap = ball higher, as on the rig
    ax_gap.legend(loc="best", fontsize=8)
    ax_gap.set_title(title)
    ax_cur.set_ylabel("coil current I_c [A]")
    ax_volt.set_ylabel("coil voltage V [V]")
    ax_err.set_ylabel("error r − x_b [mm]")
    ax_err.set_xlabel("time t [s]")
    if len(runs) > 1:
        ax_cur.legend(loc="best", fontsize=8)
    for ax in panels:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def cps_figure(title: str, spectra: dict[str, tuple[np.ndarray, np.ndarray]]) -> Figure:
    """Cumulative power spectrum of the tracking error, one curve per controller (Fig. 10)."""
    fig = new_figure(figsize=(8, 4.5))
    ax = fig.subplots()
    for label, (f, cps) in spectra.items():
        ax.semilogx(f[1:], cps[1:], label=label)
    ax.set_xlabel("frequency f [Hz]")
    ax.set_ylabel("cumulative power spectrum CPS_e [mm²]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def analysis_figures(analysis) -> tuple[Figure, Figure]:
    """(Bode of the loop, |S_yd| and |R_ud| against the 6 dB bound) as matplotlib figures."""
    w = analysis.omega_rad_s
    bode = new_figure(figsize=(8, 6))
    ax_mag, ax_phase = bode.subplots(2, 1, sharex=True)
    ax_mag.semilogx(w, 20 * np.log10(np.abs(analysis.loop)))
    ax_mag.axhline(0, color="k", lw=0.6)
    ax_mag.set_ylabel("|L| [dB]")
    ax_mag.set_title(
        f"{analysis.controller} loop broken at the plant input, {analysis.gap_mm:g} mm: "
        + (
            f"PM {analysis.phase_margin_deg:.1f}°, delay margin {analysis.delay_margin_ms:.1f} ms"
            if analysis.internally_stable
            else "the closed loop is unstable (no margins)"
        )
    )
    ax_phase.semilogx(w, np.degrees(np.unwrap(np.angle(analysis.loop))))
    ax_phase.set_ylabel("∠L [deg]")
    ax_phase.set_xlabel("frequency ω [rad/s]")
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", alpha=0.3)
    bode.tight_layout()

    sens = new_figure(figsize=(8, 4.5))
    ax = sens.subplots()
    ax.semilogx(w, 20 * np.log10(np.abs(analysis.s_yd) / analysis._kb), label="|S_yd|/K_b (eq. 15)")
    ax.semilogx(w, 20 * np.log10(np.abs(analysis.r_ud)), label="|R_ud| (eq. 16)")
    ax.axhline(6.0, color="r", ls="--", lw=1, label="6 dB bound")
    ax.set_xlabel("frequency ω [rad/s]")
    ax.set_ylabel("magnitude [dB]")
    ax.set_title(
        f"Disturbance sensitivities, {analysis.controller} at {analysis.gap_mm:g} mm "
        f"(H∞ cost of eq. 17: {analysis.hinf_cost:.3f})"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    sens.tight_layout()
    return bode, sens
