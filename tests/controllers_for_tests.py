"""Controllers that live outside the project's packages, for the tests that import them by
``module:attr`` (the tests put this directory on PYTHONPATH)."""

from maglev.sim.builtin import PIVParams, piv


def rejecting_factory(params, plant):
    """A design that refuses its settings: the user's input is at fault."""
    raise ValueError("cannot design with these settings")


def buggy_factory(params, plant):
    """A design with a bug in it: a traceback, not a usage error."""
    return {}["missing"]


CALLS = []


def counting_piv(params, plant):
    """Quanser's PIV, counting its designs."""
    CALLS.append(plant.dt)
    return piv(PIVParams(), plant)


class Opaque:
    """A built-in law behind only dt, reset() and step(): no linear_system() to read."""

    def __init__(self, inner):
        self._inner = inner
        self.dt = inner.dt

    def reset(self, initial_gap_m=None):
        self._inner.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m):
        return self._inner.step(t_s, ref_m, gap_meas_m)


class OpaqueMeasuring(Opaque):
    """A built-in law that measures the current, behind dt, reset() and its five-argument step()."""

    measures_current = True

    def step(self, t_s, ref_m, gap_meas_m, current_meas_A, voltage_V):
        return self._inner.step(t_s, ref_m, gap_meas_m, current_meas_A, voltage_V)


class Recording:
    """PIV that measures the current: it records every step's arguments (``seen``)."""

    measures_current = True

    def __init__(self, params, plant):
        from maglev.sim.builtin import PIVParams, piv

        self._inner = piv(PIVParams(), plant)
        self.dt = plant.dt
        self.seen = []

    def reset(self, initial_gap_m=None):
        self._inner.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m, current_meas_A, voltage_V):
        self.seen.append((t_s, gap_meas_m, current_meas_A, voltage_V))
        return self._inner.step(t_s, ref_m, gap_meas_m)


def opaque(name):
    """A factory of (params, plant) for the built-in ``name``, hidden behind ``Opaque``."""
    from maglev.controllers.base import measures_current
    from maglev.sim import registry

    spec = registry.resolve(name)

    def factory(params, plant):
        inner = spec.factory(params, plant)
        return OpaqueMeasuring(inner) if measures_current(inner) else Opaque(inner)

    factory.Params = spec.params
    factory.label = f"opaque {name}"
    return factory


opaque_piv, opaque_lqr, opaque_eimc, opaque_mpc = opaque("piv"), opaque("lqr"), opaque("eimc"), opaque("mpc")


class FullCurrent:
    """Commands 3 A whatever the gap: from levitation the ball flies into the magnet."""

    label = "3 A"

    def __init__(self, params, plant):
        self.dt = plant.dt

    def reset(self, initial_gap_m=None):
        pass

    def step(self, t_s, ref_m, gap_meas_m):
        return 3.0


class Failing:
    """Quanser's PIV, until it fails the way ``controller.mode`` says: "raise" on its 100th step,
    "nan" from its 100th step, "slow" (one 50 ms step on the 100th), "spin" or "block" (its
    100th step never returns: a busy loop, or a sleep of a day) or "high" (5 A throughout)."""

    label = "failing PIV"

    class Params(__import__("pydantic").BaseModel):
        mode: str = "raise"

    def __init__(self, params, plant):
        from maglev.sim.builtin import PIVParams, piv

        self.mode, self.dt, self._piv, self.steps = params.mode, plant.dt, piv(PIVParams(), plant), 0

    def reset(self, initial_gap_m=None):
        self._piv.reset(initial_gap_m)
        self.steps = 0

    def step(self, t_s, ref_m, gap_meas_m):
        self.steps += 1
        if self.mode == "high":
            return 5.0
        if self.steps == 100:
            if self.mode == "raise":
                raise RuntimeError("a bug on the 100th step")
            if self.mode == "slow":
                import time

                time.sleep(0.05)
            if self.mode == "spin":
                while True:
                    pass
            if self.mode == "block":
                import time

                time.sleep(86_400.0)
        if self.mode == "nan" and self.steps >= 100:
            return float("nan")
        return self._piv.step(t_s, ref_m, gap_meas_m)


class Hanging(Failing):
    """``Failing`` whose 100th step never returns (a busy loop), by default."""

    class Params(Failing.Params):
        mode: str = "spin"
