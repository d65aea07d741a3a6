"""PNG frames of a run rendered by MuJoCo's own Renderer, ``fps`` per simulated second
(``MUJOCO_GL=egl`` renders without a GPU); the ball at each frame's recorded gap.
"""

from __future__ import annotations

import io

from maglev.twin.params import GAP_JOINT
from maglev.view.animation import frames


def render_png(result, out_dir, fps: int = 10, width: int = 640, height: int = 480) -> int:
    """Render the frames into ``out_dir`` (``frame_00000.png``, …); returns how many."""
    import mujoco
    from PIL import Image

    from maglev.outputs import write_bytes_atomic
    from maglev.twin.model import load_model

    model = load_model(**result.config.plant_overrides())
    data = mujoco.MjData(model)
    joint = model.joint(GAP_JOINT)
    count = 0
    with mujoco.Renderer(model, height, width) as renderer:
        for i in frames(result, fps):
            data.qpos[joint.qposadr[0]] = result.trace["gap_m"][i]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera="front")
            buffer = io.BytesIO()
            Image.fromarray(renderer.render()).save(buffer, format="png")
            write_bytes_atomic(out_dir / f"frame_{count:05d}.png", buffer.getvalue())
            count += 1
    return count
