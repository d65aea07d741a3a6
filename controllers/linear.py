"""The implemented controllers as python-control systems, for analysis.

Each system is assembled from the very coefficients the controller steps with (its blocks'
``num_z``/``den_z``), so an analysis of it is an analysis of the implementation.  Signals are
deviations from the operating point: inputs ``r`` (reference) and ``y`` (measured gap),
output ``u`` (current command).  Saturations are left out (the linear regime).
"""

from __future__ import annotations

import control
import numpy as np

from maglev.controllers.base import NoLinearModel, measures_current
from maglev.controllers.blocks import ClampedIntegrator, DiscreteTF


def block_system(block: DiscreteTF, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """b(z⁻¹)/a(z⁻¹) as a discrete transfer function in z (equal lengths: same coefficients)."""
    return control.tf(block.num_z, block.den_z, block.dt, inputs=inputs, outputs=outputs, name=name)


def delay_system(n: int, dt: float, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """z⁻ⁿ."""
    return control.tf([1.0], [1.0] + [0.0] * n, dt, inputs=inputs, outputs=outputs, name=name)


def integrator_system(integ: ClampedIntegrator, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """K·T/(z − 1), the forward-Euler integrator inside its clamps."""
    return control.tf([integ.gain * integ.dt], [1.0, -1.0], integ.dt, inputs=inputs, outputs=outputs, name=name)


def gain_system(k: float, dt: float, inputs: str, outputs: str, name: str) -> control.TransferFunction:
    """A static gain k."""
    return control.tf([k], [1.0], dt, inputs=inputs, outputs=outputs, name=name)


class BadLinearModel(ValueError):
    """A controller's ``linear_system()`` is not a discrete (r, y) → u system at its own dt."""


def controller_system(controller) -> control.LTI:
    """The controller's own ``linear_system()``: a discrete LTI from (r, y) to u, in deviations;
    from (r, y, i_meas) to u for a controller that measures the current (``base.measures_current``).

    Raises NoLinearModel for a controller that offers none (the analysis then identifies the
    loop numerically, or reports the linear metrics as not available), BadLinearModel for one
    that is not (r, y) → u, discrete at the controller's dt."""
    name = type(controller).__name__
    linear = getattr(controller, "linear_system", None)
    system = linear() if linear is not None else None
    if system is None:
        raise NoLinearModel(f"{name} has no linear_system()")
    inputs = ["r", "y", "i_meas"] if measures_current(controller) else ["r", "y"]
    if not isinstance(system, control.LTI):
        raise BadLinearModel(f"{name}.linear_system() must return a python-control system, not {type(system).__name__}")
    if system.ninputs != len(inputs) or system.noutputs != 1:
        raise BadLinearModel(
            f"{name}.linear_system() must map ({', '.join(inputs)}) to u: it has {system.ninputs} inputs and "
            f"{system.noutputs} outputs"
        )
    if not control.isdtime(system, strict=True) or abs(system.dt - controller.dt) > 1e-12 * controller.dt:
        raise BadLinearModel(
            f"{name}.linear_system() must be discrete with dt = {controller.dt!r} s, not {system.dt!r}"
        )
    ss = control.ss(system)
    if not all(np.all(np.isfinite(np.asarray(m, dtype=complex))) for m in (ss.A, ss.B, ss.C, ss.D)):
        raise BadLinearModel(f"{name}.linear_system() has matrices that are not finite")
    if list(system.input_labels) == inputs and list(system.output_labels) == ["u"]:
        return system
    # named by position: inputs (r, y[, i_meas]), output u
    return control.ss(ss.A, ss.B, ss.C, ss.D, ss.dt, inputs=inputs, outputs=["u"], name=name)
