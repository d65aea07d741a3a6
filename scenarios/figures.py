"""Figures in the manner of the paper's Figs. 6–10: labelled axes, units, one panel per signal."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def scenario_figure(title: str, runs) -> plt.Figure:
    """Gap and reference [mm], coil current [A] and tracking error [mm] against time [s]."""
    fig, (ax_gap, ax_cur, ax_err) = plt.subplots(3, 1, figsize=(9, 8), sharex=True,
                                                 gridspec_kw={"height_ratios": [2, 1, 1]})
    for index, (variant, result) in enumerate(runs):
        t = result.trace["time_s"]
        color = f"C{index}"
        label = variant.label if len(runs) > 1 else result.config.controller.upper()
        if index == 0 or len({r.config.reference for _, r in runs}) > 1:
            ax_gap.plot(t, result.trace["ref_m"] * 1e3, color="k", lw=0.8, ls="--", label="reference r")
        ax_gap.plot(t, result.trace["gap_m"] * 1e3, color=color, lw=1.0, label=f"gap x_b ({label})")
        ax_cur.plot(t, result.trace["current_A"], color=color, lw=0.8, label=label)
        ax_err.plot(t, result.error_m * 1e3, color=color, lw=0.8, label=label)
        if result.outcome.status.value != "ok":
            for ax in (ax_gap, ax_cur, ax_err):
                ax.axvline(result.outcome.t_end_s, color=color, ls=":", lw=1.0)
            ax_gap.annotate(f"{result.outcome.status.value} at {result.outcome.t_end_s:.3f} s",
                            (result.outcome.t_end_s, result.trace["gap_m"][-1] * 1e3), color=color,
                            fontsize=8, xytext=(5, 5), textcoords="offset points")
    ax_gap.set_ylabel("gap x_b [mm]")
    ax_gap.invert_yaxis()  # smaller gap = ball higher, as on the rig
    ax_gap.legend(loc="best", fontsize=8)
    ax_gap.set_title(title)
    ax_cur.set_ylabel("coil current I_c [A]")
    ax_err.set_ylabel("error r − x_b [mm]")
    ax_err.set_xlabel("time t [s]")
    if len(runs) > 1:
        ax_cur.legend(loc="best", fontsize=8)
    for ax in (ax_gap, ax_cur, ax_err):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def cps_figure(title: str, spectra: dict[str, tuple[np.ndarray, np.ndarray]]) -> plt.Figure:
    """Cumulative power spectrum of the tracking error, one curve per controller (Fig. 10)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, (f, cps) in spectra.items():
        ax.semilogx(f[1:], cps[1:], label=label)
    ax.set_xlabel("frequency f [Hz]")
    ax.set_ylabel("cumulative power spectrum CPS_e [mm²]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig
