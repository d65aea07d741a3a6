"""A controller's step failing: the one definition of what its run reports (message and error).

A step of a controller fails when it

    raises any BaseException but KeyboardInterrupt and SystemExit (which end the program; the
        watchdog's ControllerTimeout is its own case below)
                          → "the controller raised T"            error: T, its message, the traceback
    is stopped by the watchdog (``controllers.watchdog``)
                          → "one controller step did not return within …"
    returns what is not a real number (``numbers.Real`` or a NumPy real scalar; a bool, str,
        Decimal, complex or array is not)
                          → "the controller returned T …, not a real number (a current command [A])"
    returns a real number that is not finite
                          → "the controller returned nan, not a finite current command [A]"
    returns, but after longer than its limit
                          → "one controller step took … s (limit … s)"

and its run ends with ``controller_error`` and that error (type, message, traceback).  The
traceback is the step's own, from the call into the controller down (the frames of the loop
that called it are not part of the controller's failure), so a controller fails in the same
words in a single run (``sim.loop``) and as a batch's member (``sim.members``); the callers
outside a run (the identification of ``maglev analyze``, the environment's ``ControllerPolicy``)
refuse the same values in the same words (``real_command``).
"""

from __future__ import annotations

import math
import numbers
import traceback

import numpy as np

from maglev.controllers.watchdog import ControllerTimeout, overrun_message

#: what a controller's step may raise that is not its failure: the program is asked to end
PASS_THROUGH = (KeyboardInterrupt, SystemExit)

#: a failed step: the run's message, and the error (type, message, traceback)
Failure = tuple[str, dict[str, str]]


def passes(error: BaseException, watchdog) -> bool:
    """Whether ``error`` from a step is not the controller's failure and goes on up: the program
    asked to end, or raised by the handler of a timer the watchdog's caller had armed."""
    return isinstance(error, PASS_THROUGH) or error is watchdog.passing


def as_command(value: object) -> float | None:
    """A step's command as a float, if it is a real number (``numbers.Real`` or a NumPy real
    scalar, not a bool); None otherwise."""
    if isinstance(value, float):
        return float(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.integer, np.floating)):
        return None
    return float(value)


class NotACommand(TypeError):
    """A controller's step returned something that is not a current: its type and value."""


def not_a_command(value: object, command: float | None) -> str | None:
    """What is wrong with a step that returned ``value`` (``command``: ``as_command(value)``):
    "returned str '1.0', not a real number …", "returned nan, …", or None for a finite real
    number.  The one wording of the single run, the batch, the identification and the policy."""
    if command is None:
        text = repr(value)
        text = text if len(text) <= 40 else text[:37] + "..."
        return f"returned {type(value).__name__} {text}, not a real number (a current command [A])"
    if not math.isfinite(command):
        return f"returned {command}, not a finite current command [A]"
    return None


def real_command(value: object) -> float:
    """A step's command as a finite float (:func:`as_command`'s rule), or NotACommand saying
    what it was (:func:`not_a_command`)."""
    command = as_command(value)
    why = not_a_command(value, command)
    if why is not None:
        raise NotACommand(why)
    assert command is not None
    return command


def raised(error: BaseException, limit_s: float) -> Failure:
    """The failure of a step that raised ``error`` (called inside the ``except`` that caught
    it, in the frame that called the step): the watchdog's overrun, or the controller's own."""
    tb = error.__traceback__
    text = "".join(traceback.format_exception(type(error), error, tb.tb_next if tb is not None else None))
    if isinstance(error, ControllerTimeout):
        message = overrun_message(limit_s)
        return message, {"type": "ControllerTimeout", "message": message, "traceback": text}
    name = type(error).__name__
    return f"the controller raised {name}", {"type": name, "message": str(error), "traceback": text}


def returned(value: object, command: float | None, took_s: float, limit_s: float) -> Failure | None:
    """The failure of a step that returned ``value`` (``command``: ``as_command(value)``)
    after ``took_s``, or None if it is a finite real number in time."""
    why = not_a_command(value, command)
    if why is not None:
        message = f"the controller {why}"
    elif took_s > limit_s:
        message = f"one controller step took {took_s:.3g} s (limit {limit_s:g} s)"
    else:
        return None
    return message, {"type": "ControllerError", "message": message, "traceback": ""}


__all__ = [
    "PASS_THROUGH",
    "Failure",
    "NotACommand",
    "as_command",
    "not_a_command",
    "passes",
    "raised",
    "real_command",
    "returned",
]
