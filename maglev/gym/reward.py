"""The environment's reward: a shaped one with a gradient everywhere (default), or today's.

After the action u_k, at t_{k+1}, with e = r − x_b on the true gap (as the scenarios' metrics),
u_max the action's limit (3 A, or the 24 V rail) and Δu_max its range (3 A, or 48 V):

``kind="shaped"`` (the default)::

    r_{k+1} = 1 − w_e·φ(e_{k+1}) − w_Δ·((u_k − u_{k−1})/Δu_max)² − w_u·(u_k/u_max)²   while the ball is held
    r_{k+1} = −C                                                                    on the step it is lost

    φ(e) = h/(1 + h),   h = (√(e² + δ²) − δ)/e_s        (0 at e = 0, → 1 as |e| → ∞)

- tracking, w_e·φ: smooth at 0 (quadratic within δ = 0.01 mm, below one ADC count), then
  |e|/e_s-like: its slope is w_e/e_s (0.8 per mm) at small errors, as today's, and stays
  w_e/(e_s·(1 + h)²) > 0 at every distance: 0.2 per mm at 1 mm, 0.022 per mm at 5 mm, so
  a ball held several millimetres off still learns which way is better;
- command rate, w_Δ: a law that chatters 0 ↔ 3 A every step pays w_Δ a step (0.1);
- energy, w_u: the coil's I² (its Joule power ∝ u²), w_u·(u/u_max)²: 0.009 holding at 9 mm;
- termination, C: every held step earns at least 1 − w_e − w_Δ − w_u (0.05 with the defaults)
  > 0, and losing the ball costs C = 100 (the whole discounted future 1/(1 − γ) of a perfect
  hold at γ = 0.99): a lost ball is always worse than a poor one held for as long.

``kind="legacy"`` (today's reward, named so that published numbers stay comparable)::

    r_{k+1} = max(0, 1 − |e_{k+1}|/e_s − w_u·(u_k/u_max)²),   0 on the step the ball is lost

with e_s = 1 mm and w_u = 0.1 (``Reward.legacy()``).  Every step earns between 0 and 1, so an
episode of N steps returns at most N, and while |e| < e_s the return per step of the whole
episode is R/N = 1 − mean|e|/e_s − w_u·mean (u/u_max)² (``Episode.return_per_step``); holding
at 9 mm costs 0.1·(1.286 A/3 A)² = 0.018 a step; it has no gradient beyond e_s (a ball held
2 mm off earns what a dropped one earns), and nothing penalises chatter.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, get_args, overload

import numpy as np
from pydantic import Field

from maglev.request import Request, StrictNumber

RewardKind = Literal["shaped", "legacy"]
REWARD_KINDS: tuple[RewardKind, ...] = get_args(RewardKind)


#: a weight in [0, 1]
_Weight = Annotated[StrictNumber, Field(ge=0, le=1)]


class Reward(Request):
    """The reward's kind and constants (module docstring).

    Attributes
    ----------
    kind : ``shaped`` (default) or ``legacy`` (today's).
    error_scale_mm : e_s [mm]: the error at which φ = 1/2 (shaped), or that costs a whole step (legacy).
    effort_weight : w_u, the energy term's weight on (u/u_max)² (legacy: 0.1).
    tracking_weight : w_e (shaped).
    smoothing_mm : δ, the error below which the tracking term is quadratic [mm] (shaped).
    rate_weight : w_Δ, on ((u_k − u_{k−1})/Δu_max)² (shaped).
    termination_cost : C, the loss on the step the ball is lost (shaped; legacy: 0).
    """

    kind: RewardKind = "shaped"
    error_scale_mm: Annotated[StrictNumber, Field(gt=0)] = 1.0
    effort_weight: _Weight = 0.05
    tracking_weight: _Weight = 0.8
    smoothing_mm: Annotated[StrictNumber, Field(gt=0)] = 0.01
    rate_weight: _Weight = 0.1
    termination_cost: Annotated[StrictNumber, Field(ge=0)] = 100.0

    @classmethod
    def legacy(cls, **fields: Any) -> Reward:
        """Today's reward: e_s = 1 mm, w_u = 0.1 (the other fields are not used)."""
        values: dict[str, Any] = {"kind": "legacy", "effort_weight": 0.1}
        return cls(**(values | fields))

    @property
    def lost(self) -> float:
        """The reward of the step at which the ball is lost: −C, or 0 (legacy)."""
        return 0.0 if self.kind == "legacy" else -float(self.termination_cost)

    @overload
    def __call__(self, error_m: float, action_fraction: float, rate_fraction: float = 0.0) -> float: ...
    @overload
    def __call__(self, error_m: np.ndarray, action_fraction: np.ndarray, rate_fraction: np.ndarray) -> np.ndarray: ...
    def __call__(self, error_m: Any, action_fraction: Any, rate_fraction: Any = 0.0) -> Any:
        """The reward of a step with the ball held, for e [m], u/u_max and (u_k − u_{k−1})/Δu_max:
        of floats, or element-wise of arrays (the vector environment's members), each element
        in the same IEEE arithmetic, so bit for bit the float's."""
        if self.kind == "legacy":
            value = (
                1.0 - abs(error_m) * 1e3 / self.error_scale_mm - self.effort_weight * action_fraction * action_fraction
            )
            if isinstance(value, np.ndarray):
                return np.where(value > 0.0, value, 0.0)  # NaN > 0 is false: 0, as the float's
            return value if value > 0.0 else 0.0
        sqrt = np.sqrt if isinstance(error_m, np.ndarray) else math.sqrt  # both correctly rounded
        delta = self.smoothing_mm * 1e-3
        h = (sqrt(error_m * error_m + delta * delta) - delta) / (self.error_scale_mm * 1e-3)
        return (
            1.0
            - self.tracking_weight * h / (1.0 + h)
            - self.rate_weight * rate_fraction * rate_fraction
            - self.effort_weight * action_fraction * action_fraction
        )
