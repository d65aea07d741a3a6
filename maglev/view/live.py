"""A live view: the run drawn while it is simulated, paced to real time.

The loop calls back every 1/FPS s of simulated time; the callback draws the plant's state and
sleeps until the wall clock has caught up with the simulated time t (so t never runs ahead).
"""

from __future__ import annotations

import time

from maglev.view.animation import FPS
from maglev.view.scene import MaglevScene


def play_live(scene: MaglevScene, prepared, progress: bool = True):
    """Run ``prepared`` (a ``sim.runner.PreparedRun``) while drawing it, paced to real time;
    returns the RunResult.

    The loop calls back every 1/FPS s of simulated time; the callback draws the plant's
    state and sleeps until the wall clock has caught up with the simulation.
    """
    from maglev.sim.runner import run

    reference = prepared.reference_m
    every = max(1, int(round(prepared.config.rate_hz / FPS)))
    start = time.perf_counter()

    def draw(plant, k):
        i = min(k, len(reference) - 1)
        scene.apply(scene.vis, plant.gap_m, reference[i], plant.current_A)
        if k % (every * 10) == 0:
            scene.text(
                [
                    f"t = {plant.time_s:.2f} s",
                    f"x = {plant.gap_m * 1e3:.3f} mm",
                    f"r = {reference[i] * 1e3:.3f} mm",
                    f"I = {plant.current_A:.3f} A",
                ]
            )
        delay = plant.time_s - (time.perf_counter() - start)
        if delay > 0:
            time.sleep(delay)

    return run(prepared, progress=False, on_tick=draw, tick_every=every)
