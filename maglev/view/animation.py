"""A recorded run as a meshcat animation: one frame per 1/FPS s of simulated time.

Frame k shows the trace sample nearest k/FPS s (every ``rate_hz/FPS``-th sample, and always the
last, so a run that lost the ball is shown up to the loss).
"""

from __future__ import annotations

import numpy as np

from maglev.view.scene import MaglevScene

FPS = 30


def frames(result, fps: int = FPS):
    """Indices of the trace samples shown at ``fps`` (the last sample always included)."""
    step = max(1, int(round(result.config.rate_hz / fps)))
    index = np.arange(0, len(result.trace), step)
    if len(result.trace) and index[-1] != len(result.trace) - 1:
        index = np.append(index, len(result.trace) - 1)
    return index


def build_animation(scene: MaglevScene, result, fps: int = FPS):
    """The recorded run as a meshcat animation: one frame per 1/fps s of simulated time."""
    from meshcat.animation import Animation

    animation = Animation(default_framerate=fps)
    trace = result.trace
    for i in frames(result, fps):
        frame = int(round(trace["time_s"][i] * fps))
        with animation.at_frame(scene.vis, frame) as target:
            scene.apply(target, trace["gap_m"][i], trace["ref_m"][i], trace["current_A"][i])
    return animation
