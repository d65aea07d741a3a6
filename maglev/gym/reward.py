"""The environment's reward: the tracking error in millimetres and a small effort term.

After the action u_k, at t_{k+1}:

    r_{k+1} = max(0, 1 − |e_{k+1}|/e_s − w·(u_k/u_max)²),   e = r − x_b  (true gap, as the scenarios' metrics)

with e_s = 1 mm and w = 0.1 by default, u_max the action's limit (3 A, or 24 V), and
r_{k+1} = 0 on the step at which the twin reports the ball lost (``sim.status``).

Scale.  Every step earns between 0 and 1, so an episode of N steps returns at most N, and
while |e| < e_s the mean reward per step is

    R/N = 1 − mean|e|/e_s − w·mean (u/u_max)²        (with e_s = 1 mm: 1 − the mean error in mm)

- A ball lost after n steps returns less than n, whatever it did: losing the ball can never
  pay, because no step's reward is negative.
- Holding the ball at x_0 costs w·(I_c0(x_0)/3 A)² per step of current command: 0.018 at
  9 mm (I_c0 = 1.286 A), the same for every controller; a controller's own effort is the
  spread of its command about I_c0.  (In voltage mode u_max is 24 V and holding costs
  w·(R·I_c0/24 V)² = 0.035: returns compare within one action mode.)
- A controller that holds a set-point to the sensor's noise (a few µm) scores about 0.98 N; a
  mean error of 0.25 mm on eq. (37) scores 1 − 0.25 − 0.02 ≈ 0.73 N; the zero action loses a
  levitating ball within 49 ms (the coil's current is gone after τ_c·ln(1 + R·I_c0/24 V) =
  17 ms, then at most 32 ms of free fall to the post), so it scores under 0.025 N in a 2 s
  episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Reward:
    """The reward's two constants (module docstring).

    Attributes
    ----------
    error_scale_mm : e_s, the tracking error that costs a whole step's reward [mm].
    effort_weight : w, the weight of the action's share of its full scale, squared.
    """

    error_scale_mm: float = 1.0
    effort_weight: float = 0.1

    def __post_init__(self):
        if not (
            isinstance(self.error_scale_mm, (int, float))
            and math.isfinite(self.error_scale_mm)
            and self.error_scale_mm > 0
        ):
            raise ValueError(f"Reward.error_scale_mm = {self.error_scale_mm!r}: must be a number > 0 mm")
        if not (isinstance(self.effort_weight, (int, float)) and 0 <= self.effort_weight <= 1):
            raise ValueError(f"Reward.effort_weight = {self.effort_weight!r}: must be a number in [0, 1]")

    def __call__(self, error_m: float, action_fraction: float) -> float:
        """r = max(0, 1 − |e|/e_s − w·(u/u_max)²) for e [m] and u/u_max."""
        value = 1.0 - abs(error_m) * 1e3 / self.error_scale_mm - self.effort_weight * action_fraction * action_fraction
        return value if value > 0.0 else 0.0
