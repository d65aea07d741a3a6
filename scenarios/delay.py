"""Tracking with an added time delay (paper section 6.3): 10 ms and 30 ms.

Set-up: the delay is a transport delay of whole samples on the current command, between the
position controller and the current loop (the EIMC's G is current command → gap, so this is
the θ of G = G*·e^(−θs)).  The EIMC's model delay is updated to θ = 1 ms + the added delay;
K2 keeps the paper's tuning (eq. 35, θ₂ = 10 ms), because eq. (24) is undefined for θ/τ₁ > 1.5
(θ > 26 ms): the paper's 30 ms case cannot have been tuned by its own rule.  The reference
is the servo pattern of eq. (37), from the post.

Metrics: the status (a lost ball is reported with its time), the peak-to-peak error during
tracking, and the linear verdict: the eigenvalues of the whole linearised interconnection
(twin at the set-point, the controller as implemented, the delay) — stable or not, and the
largest |z|.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from maglev.scenarios.metrics import peak_to_peak, rms
from maglev.scenarios.scenario import Scenario, Variant
from maglev.scenarios.servo import tracking_windows
from maglev.sim.config import RunConfig
from maglev.sim.runner import RunResult, finite_or_none


def linear_stability(config: RunConfig) -> dict:
    """The linearised loop at the set-point for ``config``: the eigenvalues of the
    interconnection, or, for a controller without ``linear_system()``, its identified loop."""
    from maglev.sim.analysis import closed_loop_stability

    return closed_loop_stability(config)


def model_delay_ms(config: RunConfig) -> float | None:
    """The controller's model delay θ [ms], for a controller that has one (EIMC, IMC)."""
    params = config.controller_spec.params.model_validate(config.controller_params)
    model_delay = getattr(params, "model_delay_ms", None)
    return None if model_delay is None else model_delay(config.delay_ms)


def delay_metrics(result: RunResult) -> dict:
    _, tracking = tracking_windows(result)
    e_mm = result.error_m * 1e3
    lost = not result.outcome.status.ok
    return {
        "added_delay_ms": result.config.delay_ms,
        "model_delay_ms": model_delay_ms(result.config),
        "stable": not lost,
        "lost_at_s": result.outcome.t_end_s if lost else None,
        "tracking_p2p_error_mm": None if lost else finite_or_none(peak_to_peak(e_mm[tracking])),
        "tracking_rms_error_mm": None if lost else finite_or_none(rms(e_mm[tracking])),
        "max_abs_error_mm": finite_or_none(np.max(np.abs(e_mm))),
    } | linear_stability(result.config)


SCENARIO = Scenario(
    name="delay",
    title="Tracking with an added delay on the current command (paper Fig. 8)",
    description=__doc__.strip(),
    base=RunConfig(controller="eimc", reference="servo", duration_s=30.0),
    metrics=delay_metrics,
    variants=(
        Variant("10 ms added", "delay-10ms", {"delay_ms": 10.0}),
        Variant("30 ms added", "delay-30ms", {"delay_ms": 30.0}),
    ),
    quick={"duration_s": 8.0},
)


#: the largest added delay ``max_stable_delay_ms`` tries [ms]: beyond twice τ₁ = 17.5 ms no
#: controller here holds the ball, and the LQR, which knows the delay, holds it there still
SEARCH_LIMIT_MS = 40.0


def max_stable_delay_ms(
    config: RunConfig, limit_ms: float = SEARCH_LIMIT_MS, on_try: Callable[[float, bool], None] | None = None
) -> float | None:
    """The largest added delay (whole samples, model delay updated) up to ``limit_ms`` for which
    the linearised loop at the set-point is stable; None if even no added delay is.

    Bisection over the whole samples 0 … n_max, on the assumption that stability is monotone in
    the delay (stable up to a limit, unstable beyond): every loop here loses its phase margin as
    the delay grows, and ``benchmarks/bench_delay_search.py`` checks it sample by sample for the
    built-ins.  About log₂(n_max) + 2 loops are evaluated instead of up to n_max + 1 (6 of 41 at
    1 kHz), each once; ``on_try(delay_ms, stable)`` is told of each."""
    step_ms = 1e3 / config.rate_hz

    def stable(n: int) -> bool:
        delay = n * step_ms
        verdict = bool(linear_stability(config.with_overrides({"delay_ms": delay}))["linear_stable"])
        if on_try is not None:
            on_try(delay, verdict)
        return verdict

    low, high = 0, int(limit_ms / step_ms + 1e-9)
    if not stable(low):
        return None
    if stable(high):
        return high * step_ms
    while high - low > 1:  # low stable, high unstable
        middle = (low + high) // 2
        if stable(middle):
            low = middle
        else:
            high = middle
    return low * step_ms
