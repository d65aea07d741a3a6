"""The environment's two renderings: MuJoCo frames (``rgb_array``) and meshcat (``human``).

Both draw the nominal model's geometry with the ball at the twin's gap: the randomised
constants change no geometry, so one renderer serves every episode.

- ``FrameRenderer``: MuJoCo's ``Renderer`` from the model's ``front`` camera, an H×W×3 uint8
  image, without shadows, reflections, skybox or multisampling: on a software OpenGL (Mesa's
  llvmpipe, what a headless machine without a GPU has) the 4096² shadow map, the reflection
  pass and the model's 4× multisampling cost about a hundred times the rest of the frame
  (≈ 200 ms against 2 ms at 480×360, ``python -m benchmarks.bench_gym``), and this scene's
  look hardly depends on them (edges are not smoothed).  It
  needs an OpenGL context: headless, set ``MUJOCO_GL=egl`` (or ``osmesa``) before mujoco is
  first imported.
- ``MeshcatView``: ``maglev.view``'s scene (ball, reference ghost, coil-current bar, force
  arrow) on ``maglev.view``'s server, drawn every 1/FPS s of simulated time and paced to real
  time, like ``maglev view --live``.  The server stops at ``close()``, when the view is
  collected, and at interpreter exit.
"""

from __future__ import annotations

import time
import weakref

import mujoco
import numpy as np

from maglev.twin.model import load_model
from maglev.twin.params import GAP_JOINT

CAMERA = "front"
#: the scene's passes a frame leaves out (module docstring)
FLAGS_OFF = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)


class RenderUnavailable(RuntimeError):
    """The rendering the environment was asked for cannot start here."""


class FrameRenderer:
    """MuJoCo frames of the ball at a gap, from the ``front`` camera."""

    def __init__(self, width_px: int, height_px: int):
        self.model = load_model()
        self.model.vis.quality.offsamples = 0  # no multisampling (module docstring)
        self.data = mujoco.MjData(self.model)
        self._gap = int(self.model.joint(GAP_JOINT).qposadr[0])
        try:
            self._renderer = mujoco.Renderer(self.model, height_px, width_px)
        except Exception as error:  # no OpenGL context: MuJoCo raises from its GL back-end
            raise RenderUnavailable(
                f"render_mode='rgb_array' needs an OpenGL context ({error}); headless, set "
                "MUJOCO_GL=egl (or osmesa) before mujoco is imported"
            ) from None
        for flag in FLAGS_OFF:
            self._renderer.scene.flags[flag] = False

    def render(self, gap_m: float) -> np.ndarray:
        """The frame with the ball at ``gap_m``: an H×W×3 uint8 array."""
        self.data.qpos[self._gap] = gap_m
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=CAMERA)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()


class MeshcatView:
    """The live meshcat scene of the environment's episode, paced to real time.

    Parameters
    ----------
    rate_hz : the environment's control rate; the scene is drawn every rate/FPS steps.
    """

    def __init__(self, rate_hz: float):
        from maglev.view import FPS, MaglevScene, MeshcatServer, ViewerUnavailable

        try:
            self.server = MeshcatServer().__enter__()
        except ViewerUnavailable as error:
            raise RenderUnavailable(str(error)) from None
        # the server process stops with this view: at close(), on collection, at interpreter exit
        self._finalizer = weakref.finalize(self, self.server.stop)
        self.scene = MaglevScene(self.server.vis, load_model())
        self.every = max(1, round(rate_hz / FPS))
        self._dt = 1.0 / rate_hz
        self._start_wall = time.perf_counter()

    @property
    def url(self) -> str:
        return self.server.url

    def restart_clock(self) -> None:
        """A new episode: real time is counted from now."""
        self._start_wall = time.perf_counter()

    def draw(self, step: int, gap_m: float, ref_m: float, current_A: float, force: bool = False) -> None:
        """Draw step ``step`` of the episode if it falls on a frame (or ``force``), then wait
        until the wall clock has caught up with the simulated time."""
        if not force and step % self.every:
            return
        self.scene.apply(self.server.vis, gap_m, ref_m, current_A)
        delay = step * self._dt - (time.perf_counter() - self._start_wall)
        if delay > 0:
            time.sleep(delay)

    def close(self) -> None:
        self._finalizer()
