"""The shooting windows, and the twin run over all of them as one ``mujoco.rollout`` batch.

The plant is open-loop unstable (the ball's pole is at √(2g/x_b) ≈ 47 rad/s at 9 mm), so the
recorded voltage replayed into one free simulation leaves the recording within tens of
milliseconds.  The recording is therefore cut into windows of ``window_s`` (60 ms, about
three unstable time constants: long enough for the constants to shape each window's motion,
short enough for the ball to stay near its recorded path from the seeds), each run from its
own initial state s_w = (x_b, ẋ_b, I).  A window is airborne when its measured gap stays
``POST_MARGIN_M`` below the post's reading and beyond ``near_magnet_gap_m`` from the magnet; the
others give their current only (the coil does not see the ball).  Near the magnet the ball's
pole √(2g/x_b) grows until a window holds more than ``MAX_GROWTH`` of its time constants: an
error in the window's estimated state then grows e^4 = 55-fold across it, and the windows of a
launch that passes 1.3 mm from the magnet (ω_b·W = 7) left a 65 µm residual that bent every
constant (K_m −9 %) and called a rung of the ladder that is not there.

All windows run as one ``mujoco.rollout`` batch (``TwinBatch``).  ``mujoco.sysid`` is not
used: its residual builds every perturbed model's rollouts on MjData made from the first
model, and the electromagnet plugin caches its constants in MjData, so the Jacobian columns
of K_m, R_c and L_c would be zero; it also needs extras the project does not install
(colorama, tabulate) and has no per-window initial states.  ``TwinBatch`` makes MjData per
model.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from maglev.calibrate.recording import Recording
from maglev.sim.fields import nominal_params
from maglev.twin.model import load_model
from maglev.twin.params import COIL_ACTUATOR, GAP_JOINT
from maglev.twin.plant import steps_per_period

#: The shooting windows' length [s].
DEFAULT_WINDOW_S = 0.06
#: A window is used for the motion only if its gap stays this far below the largest [m].
POST_MARGIN_M = 0.3e-3
#: ... and its ball's unstable pole ω_b = √(2g/x_b) times the window's length at most this.
MAX_GROWTH = 4.0


def near_magnet_gap_m(window_s: float) -> float:
    """The gap below which a window of ``window_s`` holds more than ``MAX_GROWTH`` unstable time
    constants, √(2g/x)·W > MAX_GROWTH ⟺ x < 2g·(W/MAX_GROWTH)² (4.4 mm for 60 ms; the servo
    pattern flies 7.5–10.5 mm) [m]."""
    return 2 * nominal_params().gravity_m_s2 * (window_s / MAX_GROWTH) ** 2


@dataclass(frozen=True)
class Windows:
    """Windows of ``length`` samples starting at ``start``; the motion is fitted where ``airborne``."""

    start: np.ndarray
    length: int
    airborne: np.ndarray
    near_magnet: np.ndarray | None = None  # windows too near the magnet for their motion to be fitted

    def __post_init__(self):
        if self.length < 3:
            raise ValueError(f"Windows.length = {self.length}: must be ≥ 3 samples")
        if len(self.start) != len(self.airborne):
            raise ValueError("Windows.start and Windows.airborne must have one entry per window")

    def __len__(self) -> int:
        return len(self.start)

    def indices(self) -> np.ndarray:
        """Sample index of every window's every sample, (windows × length)."""
        return _sample_indices(self.start, self.length)


def _sample_indices(start: np.ndarray, length: int) -> np.ndarray:
    return start[:, None] + np.arange(length)[None, :]


def make_windows(
    recording: Recording,
    first: int,
    stop: int,
    length: int,
    max_windows: int | None = None,
    *,
    post_level_m: float,
    cover: bool = False,
) -> Windows:
    """Back-to-back windows of ``length`` samples in [first, stop), at most ``max_windows``
    (evenly spread); with ``cover``, one more ending at ``stop`` so that every sample is in one.
    A window is airborne if its measured gap stays ``POST_MARGIN_M`` below ``post_level_m``, the
    post's reading (not the recording's largest gap: a run that never touches the post flies
    everywhere), and beyond ``near_magnet_gap_m`` from the magnet."""
    starts = np.arange(first, stop - length + 1, length)
    if max_windows is not None and starts.size > max_windows:
        starts = starts[np.round(np.linspace(0, starts.size - 1, max_windows)).astype(int)]
    if cover and stop - length >= first and (starts.size == 0 or starts[-1] + length < stop):
        starts = np.append(starts, stop - length)
    gaps = recording.gap_meas_m[_sample_indices(starts, length)]
    near = np.any(gaps <= near_magnet_gap_m(length / recording.rate_hz), axis=1)
    airborne = np.all(gaps < post_level_m - POST_MARGIN_M, axis=1) & ~near
    return Windows(starts, length, airborne, near)


def _default_threads() -> int:
    """The cores this process may run on, at most 8."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, 8))


class TwinBatch:
    """The twin's windows as one ``mujoco.rollout`` batch.

    Window w starts at sample k_w from (x_b, ẋ_b, I) and runs under the recorded voltages
    V[k_w], …, V[k_w + W − 2], each held for the n = T/h physics steps of one sample; it
    returns x_b and I at samples k_w, …, k_w + W − 1.

    Every model gets MjData of its own: the electromagnet plugin caches its constants in
    mjData when the data is made, so a rollout of a model on data made from another would
    run with the other's constants.
    """

    _CACHE = 16

    def __init__(self, recording: Recording, windows: Windows, nthread: int | None = None):
        model = load_model()
        self.n_sub = steps_per_period(recording.period_s, model.opt.timestep)
        self.windows = windows
        volts = recording.voltage_V[windows.indices()[:, :-1]]
        self._control = np.ascontiguousarray(np.repeat(volts, self.n_sub, axis=1)[:, :, None])
        self._nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        joint, actuator = model.joint(GAP_JOINT), model.actuator(COIL_ACTUATOR)
        self._i_gap = 1 + int(joint.qposadr[0])
        self._i_vel = 1 + model.nq + int(joint.dofadr[0])
        self._i_cur = 1 + model.nq + model.nv + int(model.actuator_actadr[actuator.id])
        self._time = recording.time_s[windows.start]
        self._nthread = _default_threads() if nthread is None else nthread
        self._pool = mujoco.rollout.Rollout(nthread=self._nthread)
        self._models: dict[tuple, tuple[mujoco.MjModel, list[mujoco.MjData]]] = {}
        self.rollouts = 0

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._models.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _model(self, plant: Mapping[str, float]) -> tuple[mujoco.MjModel, list[mujoco.MjData]]:
        key = tuple(sorted(plant.items()))
        if key not in self._models:
            if len(self._models) >= self._CACHE:
                self._models.pop(next(iter(self._models)))
            model = load_model(**plant)
            self._models[key] = (model, [mujoco.MjData(model) for _ in range(self._nthread)])
        return self._models[key]

    def run(
        self, plant: Mapping[str, float], gap_m: np.ndarray, velocity_m_s: np.ndarray, current_A: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(x_b, I) at every window's samples, (windows × W) each, from the given initial states."""
        model, datas = self._model(plant)
        n = len(self.windows)
        initial = np.zeros((n, self._nstate))
        initial[:, 0] = self._time
        initial[:, self._i_gap] = gap_m
        initial[:, self._i_vel] = velocity_m_s
        initial[:, self._i_cur] = current_A
        state, _ = self._pool.rollout(model, datas, initial, self._control)
        self.rollouts += 1
        sampled = state[:, self.n_sub - 1 :: self.n_sub, :]
        gap = np.concatenate([gap_m[:, None], sampled[:, :, self._i_gap]], axis=1)
        current = np.concatenate([current_A[:, None], sampled[:, :, self._i_cur]], axis=1)
        return gap, current
