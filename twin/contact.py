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
``BatchContactGate`` is the same bound over N members' gates at once (``twin.batch``).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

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
        self.period_s = control_period_s
        self._half_T2 = 0.5 * control_period_s**2
        self.rail_current_A = params.voltage_limit_V / params.resistance_ohm
        self.pull_m3_per_A2_s2 = params.km / (2 * mass)  # a = pull·I²/x²
        self.min_gap_m = params.min_gap_m
        self.external_m_s2 = abs(external_force_N) / mass
        self.down_m_s2 = params.gravity_m_s2 + self.external_m_s2
        self.travel_m = params.travel_m
        self.margin_m = float(max(model.geom_margin.max(), 0.0))
        self.off = False
        self._set(False)

    def contact_possible(self, gap_m: float, velocity_m_s: float, current_A: float) -> bool:
        """Whether the ball could touch the magnet or the post within one control period."""
        i_max = max(abs(current_A), self.rail_current_A)
        nearest = max(0.5 * gap_m, self.min_gap_m)
        travel = abs(velocity_m_s) * self.period_s
        up = travel + self._half_T2 * (
            self.pull_m3_per_A2_s2 * i_max * i_max / (nearest * nearest) + self.external_m_s2
        )
        down = travel + self._half_T2 * self.down_m_s2
        return not (up < 0.5 * gap_m and gap_m - up > self.margin_m and self.travel_m - gap_m - down > self.margin_m)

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


class BatchContactGate:
    """``ContactGate.contact_possible`` over N members (``twin.batch``), from their own gates
    (the constants each gate derived: its lightest mass, external force and margin).

    The gate's bound holds over any horizon τ, not only one period: d = |ẋ_b|·τ + ½·a·τ²
    with the same a (the coil's current never leaves max(|I|, V_max/R), the ball does not
    come nearer than x_b/2, which is checked).  So the members are sorted once per ``every``
    periods with τ = every·T: one found safe over the whole horizon needs no look for that
    long; the others are decided each period with τ = T, as their own gates decide.  A member
    is stepped alone (collision detection on) only in periods its own gate looks in, and in
    all of them unless the long horizon's bound, the larger, cleared it (in practice it never
    does where the period's bound does not: ``tests/test_batch.py`` finds the same periods).
    A member whose state is replaced (an environment's reset) is decided each period until the
    next sort, the others keep what the sort found.
    """

    def __init__(self, gates: Sequence, every: int = 8):
        def column(name: str) -> np.ndarray:
            return np.array([getattr(g, name) for g in gates], dtype=float)

        self.every = every
        # each member's gate's own constants, one array each
        self.period_s, self.rail_current_A = column("period_s"), column("rail_current_A")
        self.pull_m3_per_A2_s2, self.min_gap_m = column("pull_m3_per_A2_s2"), column("min_gap_m")
        self.external_m_s2, self.down_m_s2 = column("external_m_s2"), column("down_m_s2")
        self.travel_m, self.margin_m = column("travel_m"), column("margin_m")
        self.always = ~np.array([g.enabled for g in gates])  # an ungated member: collision detection throughout
        self._left = 0
        self._unsure = self.always  # members the long horizon could not clear (decided at the first call)

    def invalidate(self, which: np.ndarray | None = None) -> None:
        """Members ``which`` (a mask; default all) had their states replaced: decided each
        period by the period's own bound until the next sort (all: sorted afresh at the next
        call).  The others' states, and what the sort found of them, stand."""
        if which is None:
            self._left = 0
        else:
            self._unsure = self._unsure | which

    def _unsafe(self, gap_m, velocity_m_s, current_A, tau_s: np.ndarray) -> np.ndarray:
        """Which members could touch within ``tau_s`` of now (the module's bound)."""
        i_max = np.maximum(np.abs(current_A), self.rail_current_A)
        nearest = np.maximum(0.5 * gap_m, self.min_gap_m)
        travel = np.abs(velocity_m_s) * tau_s
        half_tau2 = 0.5 * tau_s * tau_s
        up = travel + half_tau2 * (self.pull_m3_per_A2_s2 * i_max * i_max / (nearest * nearest) + self.external_m_s2)
        down = travel + half_tau2 * self.down_m_s2
        safe = (up < 0.5 * gap_m) & (gap_m - up > self.margin_m) & (self.travel_m - gap_m - down > self.margin_m)
        return ~safe | self.always

    def contact_possible(
        self, gap_m: np.ndarray, velocity_m_s: np.ndarray, current_A: np.ndarray, ignored: np.ndarray | None = None
    ) -> np.ndarray:
        """Which members could touch the magnet or the post within this period; never the
        ``ignored`` (lost members, parked: a falling ball would keep the long horizon from
        clearing anyone)."""
        if self._left > 0:
            self._left -= 1
        else:
            self._unsure = self._unsafe(gap_m, velocity_m_s, current_A, self.every * self.period_s)
            self._left = self.every - 1
        unsure = self._unsure if ignored is None else self._unsure & ~ignored
        if not unsure.any():
            return np.zeros_like(unsure)
        return unsure & self._unsafe(gap_m, velocity_m_s, current_A, self.period_s)
