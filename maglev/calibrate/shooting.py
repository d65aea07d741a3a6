"""The multiple-shooting problem: its residual, its Jacobian, and the least-squares solver.

Replaying the recorded controller in closed loop would need the position controller, which a
recording does not identify (only its output, the current command), and would fit the
controller's errors into the plant.  Multiple shooting needs neither: each window
(``windows``) starts from its own initial state s_w = (x_b, ẋ_b, I), estimated with the
constants, since a rig records neither the velocity nor a noise-free gap or current.  The
residual, whitened per channel,

    r = [(x̂_meas − x_meas)/σ_x (airborne windows) ; (Î − I_meas)/σ_I (all windows) ;
         (x̂_meas(T_b) − x_meas)/σ_x (samples with the ball resting on the post)]

is minimised over the constants θ by ``scipy.optimize.least_squares`` (trust-region
reflective) with the initial states projected out (variable projection, Golub–Pereyra): every
evaluation re-solves each window's s_w for the θ given, by Gauss–Newton on its three unknowns,
all windows in one batch; the Jacobian is Kaufman's, (I − Q_w·Q_wᵀ)·∂r/∂θ window by window,
Q_w a basis of ∂r/∂s_w.  The constants' columns come from forward differences through the twin
(one rollout per plugin constant), analytic for the sensor's two; the states' columns from one
perturbed rollout per state component, for all windows at once.  The samples resting on the
post (``seeds.resting_samples``) are predicted at ``post_level_gap_m``: a rig's post is a hard
stop, the ball at x_b = T_b on it; the twin's is a soft contact, its ball 2 µm deeper
(``post_rest_gap_m``).  The rest is predicted halfway, T_b + sink/2, and the offset's interval
carries the other half as a systematic bound (``uncertainty``), so neither a rig's recording nor
the twin's own has a bias beyond its interval.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import TypeAlias

import mujoco
import numpy as np
import scipy.optimize

from maglev.calibrate.constants import DRIFT_NAME, LADDER_NAMES, LINEAR, Constants
from maglev.calibrate.recording import Recording
from maglev.calibrate.windows import TwinBatch
from maglev.sim.fields import nominal_params
from maglev.twin.model import load_model
from maglev.twin.params import GAP_JOINT
from maglev.twin.quantities import quantity
from maglev.twin.sensor import bent

#: (x̂_meas of the airborne windows, x_b, Î of every window), one rollout's prediction
_Prediction: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray]
#: two arrays: a (Q, R) factorisation, a pair of Jacobian blocks, (z, ∂s*/∂θ)
_Pair: TypeAlias = tuple[np.ndarray, np.ndarray]

#: Forward-difference steps: ln of a plugin constant, and the initial states (gap [mm],
#: velocity [mm/s], current [A]).  The sensor's columns are analytic.
_STEP_LOG = 1e-6
_STEP_STATE = (1e-6, 1e-4, 1e-6)


@functools.lru_cache(maxsize=1)
def post_rest_gap_m() -> float:
    """The twin's gap with the ball at rest on the post, no current: T_b plus the contact's sink."""
    model = load_model()
    data = mujoco.MjData(model)
    joint = model.joint(GAP_JOINT)
    data.qpos[joint.qposadr[0]] = nominal_params().travel_m
    mujoco.mj_step(model, data, int(round(0.2 / model.opt.timestep)))
    return float(data.qpos[joint.qposadr[0]])


def post_sink_m() -> float:
    """How deep the twin's ball sinks into its post at rest (2 µm), which a rig's hard post does not."""
    return post_rest_gap_m() - nominal_params().travel_m


def post_level_gap_m() -> float:
    """The true gap the samples resting on the post are predicted at: T_b + sink/2, halfway
    between a rig's hard stop (T_b) and the twin's soft contact (T_b + sink)."""
    return nominal_params().travel_m + post_sink_m() / 2


class Shooting:
    """The whitened multiple-shooting residual and its Jacobian (module docstring).

    Unknowns z = [θ | x_b0 [mm] of airborne windows | ẋ_b0 [mm/s] of airborne windows | I_0 [A]
    of every window], θ_j = ln(c_j/c_j,ref) for a constant c_j > 0, c_j − c_j,ref for the
    ``LINEAR`` ones (the offset in mm, its drift ``DRIFT_NAME`` in mm/s about t̄, the fitted
    windows' mean time, the ladder's terms in their units).  Windows not airborne start on the
    post at rest; only their current is fitted.
    """

    def __init__(
        self,
        recording: Recording,
        batch: TwinBatch,
        names: Sequence[str],
        reference: Constants,
        sigma_gap_m: float,
        sigma_current_A: float,
        post_samples: np.ndarray | None = None,
        *,
        drift_mm_per_s: float = 0.0,
        drift_origin_s: float | None = None,
    ):
        self.recording, self.batch, self.names = recording, batch, tuple(names)
        self.drift_mm_per_s = drift_mm_per_s  # held, unless DRIFT_NAME is in names
        self.reference = reference
        self.sigma = (sigma_gap_m, sigma_current_A)
        windows = batch.windows
        self.air = np.flatnonzero(windows.airborne)
        self.ground = np.setdiff1d(np.arange(len(windows)), self.air)
        self.n_windows, self.n_air, self.length = len(windows), self.air.size, windows.length
        self.p = len(self.names)
        self.index = windows.indices()
        self.travel_m = nominal_params().travel_m
        self.measured_gap = recording.gap_meas_m[self.index[self.air]]
        self.measured_current = recording.current_A[self.index]
        self.post = np.empty(0, dtype=int) if post_samples is None else np.asarray(post_samples, dtype=int)
        self.post_gap_m = post_level_gap_m()
        self.measured_post = recording.gap_meas_m[self.post]
        # t̄, where a drift of the offset is zero: the fitted windows' mean time
        self.mid_time_s = float(np.mean(recording.time_s[self.index])) if drift_origin_s is None else drift_origin_s
        self._air_dt = recording.time_s[self.index[self.air]] - self.mid_time_s
        self._post_dt = recording.time_s[self.post] - self.mid_time_s
        self._last: tuple[bytes, _Prediction] | None = None  # (z, prediction) of the last rollout
        self._blocks: tuple[bytes, _Pair] | None = None  # (z, local blocks) of the last ``local_blocks``
        self._sensitivity: _Pair | None = None  # (z, ∂s*/∂θ) of the last ``projected_columns``

    # -- unknowns
    def constants(self, theta: np.ndarray) -> Constants:
        values = {}
        for name, t in zip(self.names, theta):
            if name == DRIFT_NAME:
                continue
            ref = getattr(self.reference, name)
            values[name] = ref + t if name in LINEAR else ref * math.exp(t)
        return self.reference.replace(**values)

    def theta(self, constants: Constants) -> np.ndarray:
        out = []
        for name in self.names:
            if name == DRIFT_NAME:
                out.append(self.drift_mm_per_s)
                continue
            value, ref = getattr(constants, name), getattr(self.reference, name)
            out.append(value - ref if name in LINEAR else math.log(value / ref))
        return np.array(out, dtype=float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of θ: the ladder's terms within their rows' bounds (a saturation or an
        inductance below zero is no plant), the others free."""
        low, high = np.full(self.p, -np.inf), np.full(self.p, np.inf)
        for j, name in enumerate(self.names):
            if name in LADDER_NAMES:
                q, ref = quantity(name), getattr(self.reference, name)
                low[j], high[j] = q.low - ref, q.high - ref
        return low, high

    def drift(self, z: np.ndarray) -> float:
        """ẋ_o [mm/s] at z: fitted if DRIFT_NAME is in names, else the one held."""
        return float(z[self.names.index(DRIFT_NAME)]) if DRIFT_NAME in self.names else self.drift_mm_per_s

    def measured(self, constants: Constants, gap_m: np.ndarray, drift_mm_per_s: float, dt_s) -> np.ndarray:
        """x̂_meas of true gaps at times t̄ + dt_s, the offset x_o + ẋ_o·(t − t̄)."""
        return constants.measured_gap_m(gap_m) + constants.readout_ratio * 1e-3 * drift_mm_per_s * dt_s

    def split(self, z: np.ndarray):
        p, a, n = self.p, self.n_air, self.n_windows
        return z[:p], z[p : p + a], z[p + a : p + 2 * a], z[p + 2 * a : p + 2 * a + n]

    def initial_states(self, z: np.ndarray):
        """(x_b0 [m], ẋ_b0 [m/s], I_0 [A]) of every window."""
        _, x_mm, v_mm_s, current = self.split(z)
        gap = np.full(self.n_windows, self.travel_m)
        velocity = np.zeros(self.n_windows)
        gap[self.air], velocity[self.air] = x_mm * 1e-3, v_mm_s * 1e-3
        return gap, velocity, current.copy()

    def guess(self, constants: Constants, fit_samples: int = 15) -> np.ndarray:
        """z from the data: the gap and its slope by a quadratic fit of the first samples,
        through the sensor's inverse at ``constants``; the measured current."""
        k = min(fit_samples, self.length)
        t = np.arange(k) * self.recording.period_s
        gap = constants.true_gap_m(self.recording.gap_meas_m[self.index[self.air, :k]])
        x0 = np.empty(self.n_air)
        v0 = np.empty(self.n_air)
        if self.n_air:
            design = np.column_stack([np.ones(k), t, t * t])
            coef, *_ = np.linalg.lstsq(design, gap.T, rcond=None)
            x0, v0 = coef[0], coef[1]
        current = self.recording.current_A[self.batch.windows.start]
        return np.concatenate([self.theta(constants), x0 * 1e3, v0 * 1e3, current])

    # -- prediction and residual
    def predict(self, z: np.ndarray) -> _Prediction:
        """(x̂_meas [m] of airborne windows, x_b [m], Î [A] of every window) at z."""
        key = z.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        constants = self.constants(z[: self.p])
        gap, current = self.batch.run(constants.plant(), *self.initial_states(z))
        gap_meas = self.measured(constants, gap[self.air], self.drift(z), self._air_dt)
        self._last = (key, (gap_meas, gap, current))
        return gap_meas, gap, current

    def post_prediction(self, z: np.ndarray) -> np.ndarray:
        """x̂_meas of the samples with the ball resting on the post, at the twin's rest gap."""
        constants = self.constants(z[: self.p])
        return self.measured(constants, np.full(self.post.size, self.post_gap_m), self.drift(z), self._post_dt)

    def residual(self, z: np.ndarray) -> np.ndarray:
        gap_meas, _, current = self.predict(z)
        return np.concatenate(
            [
                ((gap_meas - self.measured_gap) / self.sigma[0]).ravel(),
                ((current - self.measured_current) / self.sigma[1]).ravel(),
                (self.post_prediction(z) - self.measured_post) / self.sigma[0],
            ]
        )

    def channel_rms(self, z: np.ndarray) -> tuple[float, float]:
        """RMS of the unweighted residuals: gap [m] (airborne windows), current [A]."""
        gap_meas, _, current = self.predict(z)
        gap_error = np.concatenate(
            [(gap_meas - self.measured_gap).ravel(), self.post_prediction(z) - self.measured_post]
        )
        gap_rms = float(np.sqrt(np.mean(np.square(gap_error)))) if gap_error.size else math.nan
        return gap_rms, float(np.sqrt(np.mean(np.square(current - self.measured_current))))

    def residual_series(self, z: np.ndarray):
        """Time, gap and current residuals of the fitted windows, in time order (NaN where the gap
        is not fitted)."""
        gap_meas, _, current = self.predict(z)
        t = self.recording.time_s[self.index].ravel()
        gap = np.full(self.index.shape, np.nan)
        gap[self.air] = gap_meas - self.measured_gap
        order = np.argsort(t, kind="stable")
        return t[order], gap.ravel()[order], (current - self.measured_current).ravel()[order]

    # -- Jacobian
    def _plant_column(self, z: np.ndarray, name: str, step: float):
        """(∂x̂_meas, ∂Î)/∂θ for a plugin constant, by one perturbed rollout: θ = ln c, or c itself
        for a ladder term (stepped by its row's ``fit_step``, towards the inside of its bounds)."""
        constants = self.constants(z[: self.p])
        value = getattr(constants, name)
        if name in LADDER_NAMES:
            q = quantity(name)
            step = q.fit_step if value + q.fit_step <= q.high else -q.fit_step
            bumped = constants.replace(**{name: value + step})
        else:
            bumped = constants.replace(**{name: value * math.exp(step)})
        gap, current = self.batch.run(bumped.plant(), *self.initial_states(z))
        _, gap0, current0 = self.predict(z)
        change = gap[self.air] - gap0[self.air]
        c = constants.sensor_quadratic_per_mm * 1e3
        if c:  # ∂x̂/∂x_b = −(K_r/K_s)·(1 + 2c·u)·∂u/∂x_b, u = T_b − x_b − x_o
            change = change * (1 + 2 * c * (self.travel_m - gap0[self.air] - constants.sensor_offset_mm * 1e-3))
        return constants.readout_ratio * change / step, (current - current0) / step

    def global_columns(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """∂r/∂θ for ``names`` (default: the fitted constants), dense (rows × names)."""
        names = self.names if names is None else tuple(names)
        constants = self.constants(z[: self.p])
        _, gap0, _ = self.predict(z)
        scale = constants.readout_ratio
        columns = []
        # the sensor's distance from the post, u = T_b − x_b − x_o(t), and its quadratic term c [1/m]
        c = constants.sensor_quadratic_per_mm * 1e3
        drift_m = 1e-3 * self.drift(z)
        u_air = self.travel_m - gap0[self.air] - (constants.sensor_offset_mm * 1e-3 + drift_m * self._air_dt)
        u_post = self.travel_m - self.post_gap_m - (constants.sensor_offset_mm * 1e-3 + drift_m * self._post_dt)
        for name in names:
            if name == "sensor_gain_mm_per_V":  # ∂x̂/∂ln K_s = (K_r/K_s)·(u + c·u²)
                d_gap = scale * bent(u_air, c)
                d_current = np.zeros((self.n_windows, self.length))
                d_post = scale * bent(u_post, c)
            elif name == "sensor_offset_mm":  # ∂x̂/∂x_o = (K_r/K_s)·(1 + 2c·u), per mm
                d_gap = scale * 1e-3 * (1 + 2 * c * u_air)
                d_current = np.zeros((self.n_windows, self.length))
                d_post = scale * 1e-3 * (1 + 2 * c * u_post)
            elif name == DRIFT_NAME:  # an offset x_o + ẋ_o·(t − t̄): ∂x̂/∂ẋ_o = (K_r/K_s)·(1 + 2c·u)·(t − t̄), per mm/s
                d_gap = scale * 1e-3 * (1 + 2 * c * u_air) * self._air_dt
                d_current = np.zeros((self.n_windows, self.length))
                d_post = scale * 1e-3 * (1 + 2 * c * u_post) * self._post_dt
            elif name == "sensor_quadratic_per_mm":  # ∂x̂/∂c = −(K_r/K_s)·u², per 1/mm
                d_gap = -scale * 1e3 * u_air * u_air
                d_current = np.zeros((self.n_windows, self.length))
                d_post = -scale * 1e3 * u_post * u_post
            else:
                d_gap, d_current = self._plant_column(z, name, _STEP_LOG)
                d_post = np.zeros(self.post.size)
            columns.append(
                np.concatenate(
                    [(d_gap / self.sigma[0]).ravel(), (d_current / self.sigma[1]).ravel(), d_post / self.sigma[0]]
                )
            )
        return np.column_stack(columns)

    def local_blocks(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """∂r/∂(x_b0, ẋ_b0, I_0) per window, by one rollout per state component for all windows
        at once.  Returns (gap block (airborne × W × 3), current block (windows × W × 3)); the
        gap and velocity columns of windows not airborne are zero."""
        if self._blocks is not None and self._blocks[0] == z.tobytes():
            return self._blocks[1]
        constants = self.constants(z[: self.p])
        gap_meas0, _, current0 = self.predict(z)
        gap_block = np.zeros((self.n_air, self.length, 3))
        current_block = np.zeros((self.n_windows, self.length, 3))
        x, v, i = self.initial_states(z)
        for c, step in enumerate(_STEP_STATE):
            if c < 2 and self.n_air == 0:
                continue
            xs, vs, cs = x.copy(), v.copy(), i.copy()
            if c == 0:
                xs[self.air] += step * 1e-3
            elif c == 1:
                vs[self.air] += step * 1e-3
            else:
                cs += step
            gap, current = self.batch.run(constants.plant(), xs, vs, cs)
            gap_meas = self.measured(constants, gap[self.air], self.drift(z), self._air_dt)
            gap_block[:, :, c] = (gap_meas - gap_meas0) / step / self.sigma[0]
            current_block[:, :, c] = (current - current0) / step / self.sigma[1]
        self._blocks = (z.tobytes(), (gap_block, current_block))
        return gap_block, current_block

    def _local_factors(self, z: np.ndarray) -> tuple[_Pair, _Pair]:
        """QR factors of every window's initial-state columns: (Q, R) of (airborne × 2W × 3)
        for the airborne windows (gap rows, then current rows), and of (windows × W × 1) for the
        current of the others."""
        gap_block, current_block = self.local_blocks(z)
        air: _Pair
        if self.n_air:
            air = np.linalg.qr(np.concatenate([gap_block, current_block[self.air]], axis=1))
        else:
            air = (np.empty((0, 2 * self.length, 3)), np.empty((0, 3, 3)))
        return air, np.linalg.qr(current_block[:, :, 2:3])

    def projected_columns(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """(I − Q_w·Q_wᵀ)·∂r/∂θ window by window, Q_w a basis of window w's initial-state
        columns: the Jacobian of the residual with the initial states re-solved (Golub–Pereyra,
        in Kaufman's form), and the rows whose Gram matrix is the information on θ.

        Also keeps ∂s*/∂θ = −R_w⁻¹·Q_wᵀ·∂r/∂θ, how the optimal initial states move with θ, to
        predict them at the next θ (``predict_states``)."""
        dense = self.global_columns(z, names)
        (air_q, air_r), (ground_q, ground_r) = self._local_factors(z)
        w, a, n = self.length, self.n_air, self.n_windows
        out = dense.copy()
        gap_part = dense[: a * w].reshape(a, w, -1)
        current_part = dense[a * w : (a + n) * w].reshape(n, w, -1)
        ground = self.ground
        projected_current = current_part.copy()
        sensitivity = np.zeros((n, 3, dense.shape[1]))
        if a:
            stacked = np.concatenate([gap_part, current_part[self.air]], axis=1)
            coefficients = np.swapaxes(air_q, 1, 2) @ stacked
            sensitivity[self.air] = -np.linalg.solve(air_r, coefficients)
            stacked = stacked - air_q @ coefficients
            out[: a * w] = stacked[:, :w].reshape(a * w, -1)
            projected_current[self.air] = stacked[:, w:]
        if ground.size:
            q = ground_q[ground]
            coefficients = np.swapaxes(q, 1, 2) @ current_part[ground]
            sensitivity[ground, 2:3] = -coefficients / ground_r[ground]
            projected_current[ground] = current_part[ground] - q @ coefficients
        out[a * w : (a + n) * w] = projected_current.reshape(n * w, -1)
        if names is None:
            self._sensitivity = (z.copy(), sensitivity)
        return out  # the post rows have no initial state to eliminate

    def predict_states(self, z: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """z at the constants θ with the initial states moved to first order from the last
        ``projected_columns`` point, s*(θ) ≈ s*(θ₀) + ∂s*/∂θ·(θ − θ₀); unchanged without one."""
        p, a = self.p, self.n_air
        out = z.copy()
        out[:p] = theta
        if self._sensitivity is None:
            return out
        z0, sensitivity = self._sensitivity
        move = sensitivity @ (theta - z0[:p])
        out[p : p + a] = z0[p : p + a] + move[self.air, 0]
        out[p + a : p + 2 * a] = z0[p + a : p + 2 * a] + move[self.air, 1]
        out[p + 2 * a :] = z0[p + 2 * a :] + move[:, 2]
        return out

    def marginal_information(self, z: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
        """S = J_θᵀJ_θ − J_θᵀJ_s·(J_sᵀJ_s)⁻¹·J_sᵀJ_θ: the information on the constants once the
        windows' initial states J_s are eliminated (the Schur complement of their block of JᵀJ)."""
        projected = self.projected_columns(z, names)
        return projected.T @ projected

    # -- the windows' initial states, for given constants
    def solve_states(self, z: np.ndarray, max_iter: int = 12, tol: float = 1e-10) -> np.ndarray:
        """z with every window's initial state at its least-squares optimum for the constants in
        z: Levenberg–Marquardt on each window's 3 (or 1) unknowns, all windows in one batch.

        The first step reuses the last initial-state Jacobian, wherever it was taken (the
        states enter nearly linearly over a window, and ``predict_states`` starts close); the
        next steps take it afresh."""
        z = z.copy()
        p, a, n, w = self.p, self.n_air, self.n_windows, self.length
        cost = self._window_costs(z)
        damping = np.full(n, 1e-6)
        for iteration in range(max_iter):
            if iteration == 0 and self._blocks is not None:
                gap_block, current_block = self._blocks[1]
            else:
                gap_block, current_block = self.local_blocks(z)
            r = self.residual(z)
            r_gap, r_current = r[: a * w].reshape(a, w), r[a * w : (a + n) * w].reshape(n, w)
            step = np.zeros((n, 3))
            # airborne windows: 3 unknowns
            if a:
                jac = np.concatenate([gap_block, current_block[self.air]], axis=1)
                res = np.concatenate([r_gap, r_current[self.air]], axis=1)
                h = np.swapaxes(jac, 1, 2) @ jac
                g = np.einsum("wkc,wk->wc", jac, res)
                diagonal = np.maximum(np.diagonal(h, axis1=1, axis2=2), 1e-30)  # Marquardt's scaling
                h = h + damping[self.air, None, None] * np.eye(3) * diagonal[:, None, :]
                step[self.air] = -np.linalg.solve(h, g[:, :, None])[:, :, 0]
            ground = self.ground
            if ground.size:
                jc = current_block[ground, :, 2]
                hh = np.sum(jc * jc, axis=1) * (1 + damping[ground])
                step[ground, 2] = -np.sum(jc * r_current[ground], axis=1) / np.maximum(hh, 1e-300)
            trial = z.copy()
            trial[p : p + a] += step[self.air, 0]
            trial[p + a : p + 2 * a] += step[self.air, 1]
            trial[p + 2 * a :] += step[:, 2]
            new_cost = self._window_costs(trial)
            better = new_cost <= cost
            accepted = z.copy()
            keep_air = better[self.air]
            accepted[p : p + a][keep_air] = trial[p : p + a][keep_air]
            accepted[p + a : p + 2 * a][keep_air] = trial[p + a : p + 2 * a][keep_air]
            accepted[p + 2 * a :][better] = trial[p + 2 * a :][better]
            gain = np.where(better, cost - new_cost, 0.0)
            damping = np.where(better, np.maximum(damping / 10, 1e-9), damping * 10)
            z = accepted
            cost = np.where(better, new_cost, cost)
            if np.sum(gain) <= tol * max(np.sum(cost), 1e-300):
                break
        return z

    def _window_costs(self, z: np.ndarray) -> np.ndarray:
        """½‖r_w‖² of every window."""
        r = self.residual(z)
        a, n, w = self.n_air, self.n_windows, self.length
        costs = 0.5 * np.sum(np.square(r[a * w : (a + n) * w].reshape(n, w)), axis=1)
        if a:
            costs[self.air] += 0.5 * np.sum(np.square(r[: a * w].reshape(a, w)), axis=1)
        return costs


class Projected:
    """The constants' problem with the windows' initial states eliminated (variable projection).

    ``fun(θ)`` re-solves every window's initial state for θ (warm-started from the last θ) and
    returns the residual; ``jac(θ)`` is its Kaufman Jacobian.  ``least_squares`` sees θ only.
    """

    def __init__(self, problem: Shooting, z0: np.ndarray, on_evaluation=None):
        self.problem = problem
        self.z = problem.solve_states(z0)
        self._on_evaluation = on_evaluation

    def at(self, theta: np.ndarray) -> np.ndarray:
        if not np.array_equal(theta, self.z[: self.problem.p]):
            self.z = self.problem.solve_states(self.problem.predict_states(self.z, theta))
        return self.z

    def fun(self, theta: np.ndarray) -> np.ndarray:
        r = self.problem.residual(self.at(theta))
        if self._on_evaluation is not None:
            self._on_evaluation(0.5 * float(r @ r))
        return r

    def jac(self, theta: np.ndarray) -> np.ndarray:
        return self.problem.projected_columns(self.at(theta))


def solve(problem: Shooting, z0: np.ndarray, on_evaluation=None, max_evaluations: int = 60):
    """least_squares over the constants (trust-region reflective), initial states projected out."""
    projected = Projected(problem, z0, on_evaluation)
    if problem.p == 0:
        return projected.z, None
    low, high = problem.bounds()
    theta0 = np.clip(projected.z[: problem.p], low, high)
    result = scipy.optimize.least_squares(
        projected.fun,
        theta0,
        jac=projected.jac,
        bounds=(low, high),
        method="trf",
        x_scale="jac",
        xtol=1e-8,
        ftol=1e-9,
        gtol=1e-10,
        max_nfev=max_evaluations,
    )
    return projected.at(result.x), result
