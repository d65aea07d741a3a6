"""Building a run's controllers: the one call that designs them.

Every controller, built-in or a user's, is designed on a :class:`sim.design.DesignPlant`
(``DesignPlant`` and ``design_plant`` are imported from here too): the nominal twin
(``models/maglev.xml`` as it stands) at the run's control rate, with the run's known command
delay and its set-point (:func:`run_design_plant`).  A run whose plant constants differ from
the model's is therefore a model mismatch, as on a real rig.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from maglev.sim.config import RunConfig
from maglev.sim.design import ChainDescription, DesignPlant, design_plant, format_chain
from maglev.sim.errors import ConfigError, in_users_code, where
from maglev.sim.registry import BUILTIN

if TYPE_CHECKING:
    from maglev.controllers.base import PositionController

__all__ = [
    "ChainDescription",
    "DesignPlant",
    "build_controller",
    "check_controller",
    "design_plant",
    "format_chain",
    "run_design_plant",
]


def run_design_plant(config: RunConfig) -> DesignPlant:
    """The nominal twin as ``config``'s controller is designed on it: the run's rate, its known
    command delay and its set-point."""
    return design_plant(config.rate_hz, config.delay_ms * 1e-3, config.setpoint_mm * 1e-3)


def build_controller(config: RunConfig, plant: DesignPlant | None = None) -> PositionController:
    """The position controller ``config`` names, with its parameters, designed on ``plant``
    (default: the nominal twin at the run's rate and command delay).

    A factory that rejects its parameters (a ValueError: e.g. eq. (24) outside its domain),
    or a user's factory that fails (any ``Exception`` from the call: the user's factory is its
    outermost frame), is the user's input at fault: it becomes a ConfigError naming the
    controller (its cause chained, for ``--debug``).  What a design hands a factory
    (``DesignPlant.linearization()``, ``chain()``) is read-only.
    """
    spec = config.controller_spec
    plant = plant or run_design_plant(config)
    params = spec.params.model_validate(config.controller_params)
    try:
        with in_users_code(f"controller {spec.ref!r}: its factory"):
            controller = spec.factory(params, plant)
    except ValueError as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"controller {spec.ref!r}: {error}") from error
    except Exception as error:
        if spec.ref in BUILTIN:
            raise  # a bug of ours
        # a user's factory is the outermost frame of the call: whatever it raised, in its own
        # code, in a DesignPlant method it misused, or in a builtin it named (module:attr), is
        # the user's input failing
        raise ConfigError(f"controller {spec.ref!r}: its factory failed ({where(error)})") from error
    check_controller(controller, plant.dt, spec.ref)
    return controller


def check_controller(controller: object, dt: float, name: str) -> None:
    """The position-controller protocol (``controllers.base.PositionController``) and its period."""
    for method in ("step", "reset"):
        if not callable(getattr(controller, method, None)):
            raise ConfigError(f"controller {name!r}: {type(controller).__name__} has no {method}() method")
    period = getattr(controller, "dt", None)
    if not isinstance(period, (int, float)) or not abs(period - dt) <= 1e-12 * dt:  # NaN fails too
        raise ConfigError(f"controller {name!r}: its dt = {period!r} s must equal the control period {dt!r} s")


#: the gap a design's rate bound is taken at [m]: the set-point of the paper's experiments
RATE_BOUND_GAP_M = 9e-3


def min_design_rate_hz(gap_m: float = RATE_BOUND_GAP_M) -> float:
    """The slowest control rate a design is attempted at [Hz]: the gap error may grow at most
    e-fold per sample, p·T ≤ 1 for the ball's unstable pole p (eq. 31 at ``gap_m``).  Slower,
    the loop is all but open between samples and the designs' Riccati and pole-placement
    numerics fail (e^{pT} per sample)."""
    from maglev.sim.fields import nominal_params

    return float(nominal_params().ball_pole_rad_s(gap_m))


def design_rate_hz(rate_hz: float) -> float:
    """A control rate [Hz] a run takes (1000/n Hz: ``RunConfig``'s check, a ConfigError) and fast
    enough to design on (≥ :func:`min_design_rate_hz`: a ValueError saying what is allowed)."""
    rate = RunConfig().with_overrides({"rate_hz": rate_hz}).rate_hz
    minimum = min_design_rate_hz()
    if rate < minimum:
        raise ValueError(
            f"must be ≥ {minimum:.3g} Hz to design on (at most one e-fold growth of the ball's unstable pole, "
            f"{minimum:.3g} rad/s at {RATE_BOUND_GAP_M * 1e3:g} mm, per sample)"
        )
    return rate
