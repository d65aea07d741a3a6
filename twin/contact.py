"""Collision detection only where a contact is possible: the physics step at its floor.

The ball meets the magnet face at x_b = 0 and the post at x_b = T_b.  Over one control period
T it moves at most

    d = |ẋ_b|·T + ½·a·T²

with a the largest acceleration it can have.  Toward the magnet, a ≤ K_m·I_max²/(2·M·x²) +
F_ext/M at the nearest gap x it can reach (taken as x_b/2, and checked: d < x_b/2), where
I_max = max(|I|, V_max/(R_c + R_s)): the coil, L·dI/dt = V − R·I with |V| ≤ V_max, never
exceeds that bound once below it.  Toward the post, a ≤ g + F_ext/M (the magnet only pulls).
Where both d's stay below the distance to the surface less the geoms' contact margin, no
contact can begin within the period, and MuJoCo's collision detection (half of a free
flight's physics step) is switched off (``mjDSBL_CONTACT``); it is switched back on before
the ball can come near.  A step that finds no contact computes the same whether or not it
looked for one, so the trajectory is bit-identical (``tests/test_contact.py``).

M is the lightest mass the run may give the ball, and F_ext the largest external force on it.
"""

from __future__ import annotations

import mujoco

CONTACT_BIT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)


class ContactGate:
    """Switches ``model``'s collision detection per control period (module docstring).

    Parameters
    ----------
    model : the compiled model whose ``opt.disableflags`` the gate sets.
    params : its ``PlantParams``.
    control_period_s : T, the period the decision holds for.
    mass_kg : the lightest ball mass of the run (default: the model's).
    external_force_N : the largest external force on the ball, either way.
    enabled : False leaves collision detection on throughout (to check the gate).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        params,
        control_period_s: float,
        mass_kg: float | None = None,
        external_force_N: float = 0.0,
        enabled: bool = True,
    ):
        self.model, self.enabled = model, enabled
        mass = params.mass_kg if mass_kg is None else mass_kg
        self._T = control_period_s
        self._half_T2 = 0.5 * control_period_s**2
        self._rail_A = params.voltage_limit_V / params.resistance_ohm
        self._pull = params.km / (2 * mass)  # a = pull·I²/x²
        self._min_gap = params.min_gap_m
        self._external = abs(external_force_N) / mass
        self._down = params.gravity_m_s2 + self._external
        self._travel = params.travel_m
        self._margin = float(max(model.geom_margin.max(), 0.0))
        self.off = False
        self._set(False)

    def contact_possible(self, gap_m: float, velocity_m_s: float, current_A: float) -> bool:
        """Whether the ball could touch the magnet or the post within one control period."""
        i_max = max(abs(current_A), self._rail_A)
        nearest = max(0.5 * gap_m, self._min_gap)
        travel = abs(velocity_m_s) * self._T
        up = travel + self._half_T2 * (self._pull * i_max * i_max / (nearest * nearest) + self._external)
        down = travel + self._half_T2 * self._down
        return not (up < 0.5 * gap_m and gap_m - up > self._margin and self._travel - gap_m - down > self._margin)

    def update(self, gap_m: float, velocity_m_s: float, current_A: float) -> None:
        """Collision detection off for the next period if no contact is possible, on otherwise."""
        if self.enabled:
            off = not self.contact_possible(gap_m, velocity_m_s, current_A)
            if off != self.off:
                self._set(off)

    def _set(self, off: bool) -> None:
        self.off = off
        if off:
            self.model.opt.disableflags |= CONTACT_BIT
        else:
            self.model.opt.disableflags &= ~CONTACT_BIT
