"""The transport delay on the current command, found from the PI current loop's law.

The delay sits between the position controller's current command and the PI current loop,
ahead of the recorded voltage, so the plant (driven by V) does not see it: it is identified
from the controller side, where ``current_cmd_A`` is recorded, and is independent of the
plant's constants by construction.  The PI law of ``controllers.current`` in velocity form
holds for every sample inside the rail:

    V[k] − V[k−1] = K_p·(e[k] − e[k−1]) + K_i·T·e[k−1],   e[k] = clip(I_cmd[k − n], 0, 3 A) − I_meas[k]

For each whole delay n from 0 to ``MAX_DELAY_S``, (K_p, K_i) are fitted by linear least squares
trimmed of samples where the law does not hold (the amplifier switched off, a lost sample);
the delay is the n with the smallest residual.  Its resolution is one sample (the twin's delay
is whole samples); the report gives the residual's ratio at the next best n, and K_p, K_i
against the nominal design, a check of the structure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maglev.calibrate.recording import Recording, RecordingError
from maglev.controllers.base import CURRENT_COMMAND_LIMITS_A
from maglev.controllers.current import design_current_loop
from maglev.sim.fields import nominal_params

#: Delays searched: 0 to this [s].
MAX_DELAY_S = 0.05


@dataclass(frozen=True)
class DelayFit:
    """The delay on the current command, found from the PI current loop (module docstring).

    ``rms_by_delay_V[n]`` is the RMS residual of ΔV[k] with a delay of n samples; ``samples``
    minimises it, and ``next_best_ratio`` is the second-smallest RMS over the smallest.
    """

    samples: int
    delay_ms: float
    kp_V_per_A: float
    ki_V_per_A_s: float
    rms_V: float
    next_best_ratio: float
    rms_by_delay_V: tuple[float, ...]
    used_samples: int
    design_kp_V_per_A: float
    design_ki_V_per_A_s: float


def fit_delay(recording: Recording, max_delay_s: float = MAX_DELAY_S, voltage_limit_V: float | None = None) -> DelayFit:
    """ΔV[k] = K_p·Δe[k] + K_i·T·e[k−1], e[k] = clip(I_cmd[k − n], 0, 3 A) − I_meas[k], for each n.

    Samples where V[k] or V[k−1] is at the rail are left out (the PI law is not linear
    there), and so are the first n_max + 1 samples, so every delay is scored on the same set.
    """
    if recording.current_cmd_A is None:
        raise RecordingError(
            f"{Path(recording.source).name or 'the recording'}: no current_cmd_A column; "
            "the delay is only observable with the current command recorded"
        )
    params = nominal_params()
    limit = params.voltage_limit_V if voltage_limit_V is None else voltage_limit_V
    dt = recording.period_s
    n_max = max(0, int(round(max_delay_s / dt)))
    v, i_meas = recording.voltage_V, recording.current_A
    low, high = CURRENT_COMMAND_LIMITS_A
    command = np.clip(recording.current_cmd_A, low, high)
    k = np.arange(n_max + 1, len(recording))
    inside = (np.abs(v[k]) < limit * (1 - 1e-9)) & (np.abs(v[k - 1]) < limit * (1 - 1e-9))
    k = k[inside]
    if k.size < 100:
        raise RecordingError(
            f"{Path(recording.source).name}: only {k.size} samples with the voltage inside the "
            f"±{limit:g} V rail; too few to find the delay"
        )
    dv = v[k] - v[k - 1]
    rms, gains, inliers = [], [], []
    for n in range(n_max + 1):
        e = command[k - n] - i_meas[k]
        e_prev = command[k - 1 - n] - i_meas[k - 1]
        a = np.column_stack([e - e_prev, dt * e_prev])
        coef, kept = _trimmed_lstsq(a, dv)
        residual = dv - a @ coef
        rms.append(float(np.sqrt(np.mean(np.square(residual[kept])))))
        gains.append(coef)
        inliers.append(int(kept.sum()))
    order = np.argsort(rms)
    best = int(order[0])
    design = design_current_loop(params)
    ratio = rms[order[1]] / rms[best] if len(rms) > 1 and rms[best] > 0 else math.inf
    return DelayFit(
        samples=best,
        delay_ms=best * dt * 1e3,
        kp_V_per_A=float(gains[best][0]),
        ki_V_per_A_s=float(gains[best][1]),
        rms_V=rms[best],
        next_best_ratio=float(ratio),
        rms_by_delay_V=tuple(rms),
        used_samples=inliers[best],
        design_kp_V_per_A=design.kp_V_per_A,
        design_ki_V_per_A_s=design.ki_V_per_A_s,
    )


def _trimmed_lstsq(a: np.ndarray, b: np.ndarray, blocks: int = 10, passes: int = 5, cut: float = 6.0):
    """Least squares that samples breaking the law (a lost sample, the amplifier switched off
    for a while) do not steer: it starts from the median of the fits to ``blocks`` contiguous
    blocks (robust to a bad stretch shorter than half of them), then refits without the
    samples beyond ``cut`` robust σ (1.4826·MAD) until the set is stable.
    Returns (coefficients, mask of the samples kept)."""
    edges = np.linspace(0, b.size, blocks + 1).astype(int)
    parts = [
        np.linalg.lstsq(a[i:j], b[i:j], rcond=None)[0] for i, j in zip(edges[:-1], edges[1:]) if j - i > a.shape[1]
    ]
    coef = np.median(parts, axis=0) if parts else np.linalg.lstsq(a, b, rcond=None)[0]
    kept = np.ones(b.size, dtype=bool)
    floor = 1e-12 * float(np.max(np.abs(b)) or 1.0)
    for _ in range(passes):
        residual = b - a @ coef
        sigma = 1.4826 * float(np.median(np.abs(residual - np.median(residual))))
        new = np.abs(residual) <= cut * max(sigma, floor)
        if new.sum() < a.shape[1] + 2:
            break
        coef = np.linalg.lstsq(a[new], b[new], rcond=None)[0]
        if np.array_equal(new, kept):
            break
        kept = new
    return coef, kept
