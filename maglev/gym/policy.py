"""Any project controller as a policy of the environment, so that a learned policy can be
compared with the EIMC, PIV or LQR on the same episodes.

From the rig's readings (y_k, I_m,k, r_k, u_{k−1}) (``LevitationEnv.measurement``, whatever the
observation the environment gives), at t_k = k·T:

    u_k = controller.step(t_k, r_k, y_k)                         action = "current"
          (step(t_k, r_k, y_k, I_m,k, None) for a controller that measures the current)
    u_k = current_loop(controller.step(t_k, r_k, y_k), I_m,k)    action = "voltage": the PI
                                                                 current loop the environment
                                                                 runs in current mode, moved
                                                                 into the policy

and the command is sent in the environment's ``action_units`` (``LevitationEnv.to_action``).
The controller is the registry's (``sim.registry``: ``eimc``, ``piv``, ``imc``, ``lqr``, an
installed name, ``module:attr``, a class or factory of (params, plant), or a ready object),
designed as a run designs it (``sim.build.build_controller``): on the nominal twin at the
environment's rate, knowing its fixed ``command_delay_ms`` and nothing of a randomised draw.
``reset(observation)`` starts it at rest at the measured gap (a run starts it at the true
gap: the same with ``ideal_sensor``) and the voltage mode's current loop at the held voltage
u_{−1}.  With an ideal sensor, the current action and no randomisation, the episode is the run
loop's to the bit (``tests/test_gym.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium
import numpy as np

from maglev.controllers.base import measures_current
from maglev.gym.env import levitation_env
from maglev.sim import registry
from maglev.sim.build import build_controller, design_plant
from maglev.sim.config import validated
from maglev.sim.errors import where
from maglev.sim.failure import NotACommand, real_command


class ControllerFailed(RuntimeError):
    """The policy's controller failed (its ``reset`` or ``step`` raised, or a step returned no real
    number): the controller, when, and its own exception (chained as the cause).  Ctrl-C and
    ``SystemExit`` pass as they are."""


class ControllerPolicy:
    """A position controller acting in a ``LevitationEnv`` (module docstring).

    Parameters
    ----------
    env : the environment (wrappers are looked through to its ``unwrapped`` environment, whose
        readings the policy acts on; the observation it is called with is not read).
    controller : what a run's ``controller`` may name, or a class, factory or object.
    params : the controller's own parameters (``maglev config --params-of NAME``).
    """

    def __init__(self, env: gymnasium.Env, controller: Any = "piv", params: Mapping[str, Any] | None = None):
        self.env = levitation_env(env)
        options = self.env.options
        config = validated(  # a bad name or parameter: one ConfigError naming it, as a run's
            {
                "controller": registry.as_ref(controller),
                "controller_params": dict(params or {}),
                "rate_hz": options.rate_hz,
                "delay_ms": options.command_delay_ms,
            }
        )
        self.label = config.controller_label
        self.controller = build_controller(config)
        self.dt = options.dt
        self.current_loop = design_plant(options.rate_hz).current_loop() if options.action == "voltage" else None
        self._step: Callable[..., float] = self.controller.step  # three arguments, or five (measures_current)
        self._measuring = measures_current(self.controller)  # controllers.base: it reads I_m,k too
        self._k = 0

    def reset(self, observation: np.ndarray) -> None:
        """A new episode: the controller at rest at the measured gap y_0 (and, for the voltage
        action, the current loop's integrator at u_{−1}); ``observation`` is not read."""
        y, _, _, held = self.env.measurement
        try:
            self.controller.reset(y)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as error:
            raise ControllerFailed(f"controller {self.label!r}: its reset failed ({where(error)})") from error
        if self.current_loop is not None:
            self.current_loop.reset(held)
        self._k = 0

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """u_k for the observation of step k, shape (1,); :class:`ControllerFailed` if the
        controller fails."""
        y, current, ref, _ = self.env.measurement
        t_s = self._k * self.dt
        try:
            u = real_command(self._step(t_s, ref, y, current, None) if self._measuring else self._step(t_s, ref, y))
        except (KeyboardInterrupt, SystemExit):
            raise
        except NotACommand as error:
            raise ControllerFailed(f"controller {self.label!r}: its step at t = {t_s:.3f} s {error}") from None
        except BaseException as error:
            raise ControllerFailed(
                f"controller {self.label!r}: its step at t = {t_s:.3f} s failed ({where(error)})"
            ) from error
        self._k += 1
        if self.current_loop is not None:
            u = self.current_loop.step(u, current)
        return self.env.to_action(u)

    def __repr__(self) -> str:
        return f"ControllerPolicy({self.label})"
