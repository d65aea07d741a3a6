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
