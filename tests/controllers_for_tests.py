"""Controllers that live outside the project's packages, for the tests that import them by
``module:attr`` (the tests put this directory on PYTHONPATH)."""

from sim.builtin import PIVParams, piv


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


def opaque(name):
    """A factory of (params, plant) for the built-in ``name``, hidden behind ``Opaque``."""
    from sim import registry

    spec = registry.resolve(name)

    def factory(params, plant):
        return Opaque(spec.factory(params, plant))

    factory.Params = spec.params
    factory.label = f"opaque {name}"
    return factory


opaque_piv, opaque_lqr, opaque_eimc = opaque("piv"), opaque("lqr"), opaque("eimc")


class FullCurrent:
    """Commands 3 A whatever the gap: from levitation the ball flies into the magnet."""

    label = "3 A"

    def __init__(self, params, plant):
        self.dt = plant.dt

    def reset(self, initial_gap_m=None):
        pass

    def step(self, t_s, ref_m, gap_meas_m):
        return 3.0
