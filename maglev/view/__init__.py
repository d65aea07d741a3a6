"""``maglev view``: the ball in 3D with meshcat, live or replayed, and a standalone HTML export.

The scene is drawn from the compiled MJCF model itself (geometry read from ``mjModel`` by name,
at true scale, in metres).  One module per job:

- :mod:`~maglev.view.geometry`: the scene's sizes and places, read from the model;
- :mod:`~maglev.view.scene`: the meshcat scene, driven by gap, reference and current;
- :mod:`~maglev.view.animation`: a recorded run as a meshcat animation;
- :mod:`~maglev.view.export`: the standalone HTML replay with its overlay (``overlay.html``);
- :mod:`~maglev.view.server`: a meshcat server on loopback that ends with this process;
- :mod:`~maglev.view.live`: a run drawn as it is simulated, paced to real time;
- :mod:`~maglev.view.png`: frames rendered by MuJoCo's own Renderer;
- :mod:`~maglev.view.command`: ``maglev view``: its request (``ViewRequest``) and the command.
"""

from maglev.view.animation import FPS, build_animation, frames
from maglev.view.command import ViewRequest, loss_note, view_command
from maglev.view.export import CHART_WINDOW_S, export_html, overlay_data
from maglev.view.geometry import SceneGeometry
from maglev.view.live import play_live
from maglev.view.png import render_png
from maglev.view.scene import MaglevScene
from maglev.view.server import LOOPBACK, MeshcatServer, ViewerUnavailable

__all__ = [
    "CHART_WINDOW_S",
    "FPS",
    "LOOPBACK",
    "MaglevScene",
    "MeshcatServer",
    "SceneGeometry",
    "ViewRequest",
    "ViewerUnavailable",
    "build_animation",
    "export_html",
    "frames",
    "loss_note",
    "overlay_data",
    "play_live",
    "render_png",
    "view_command",
]
