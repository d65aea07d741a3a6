"""The meshcat scene of one model, driven by gap, reference and current.

The parts are drawn from :class:`~maglev.view.geometry.SceneGeometry`; a translucent ghost ball
shows the reference, a bar beside the coil the coil current (0–3 A), an arrow above the ball the
magnetic force F = K_m·I²/(2·x_b²) (``twin.reference.magnetic_force_N``).
"""

from __future__ import annotations

import numpy as np

from maglev.twin import reference as physics
from maglev.twin.params import PlantParams
from maglev.view.geometry import SceneGeometry

#: the camera's distance per metre of apparatus height: meshcat's 75° field of view shows
#: 2·tan(37.5°) = 1.53 times the distance, so 1.0 leaves a 50 % margin around it
CAMERA_DISTANCE_PER_M = 1.0
BAR_HEIGHT_M = 0.05  # the current bar at 3 A
BAR_FULL_SCALE_A = 3.0
ARROW_M_PER_N = 0.02  # force arrow: 2 cm per newton (the ball's weight, 0.67 N, is 13 mm)
COLOURS = {
    "core": 0x59595F,
    "coil": 0xB87333,
    "post": 0x141414,
    "ball": 0xC0C0C8,
    "ghost": 0x3C8CFF,
    "bar": 0xFF5500,
    "arrow": 0xFFD000,
}


def _translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


# meshcat's cylinders lie along y; the model's along z
_Y_TO_Z = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


class MaglevScene:
    """The meshcat scene of one model, driven by gap, reference and current."""

    def __init__(self, vis, model):
        import meshcat.geometry as g

        self.g = g
        self.vis = vis
        self.geometry = SceneGeometry.from_model(model)
        self.params = PlantParams.from_model(model)
        geo = self.geometry
        root = vis["maglev"]
        for name, (radius, half, z), opacity in (
            ("core", geo.core, 1.0),
            ("coil", geo.coil, 0.55),
            ("post", geo.post, 1.0),
        ):
            root[name].set_object(
                g.Cylinder(2 * half, radius),
                g.MeshPhongMaterial(color=COLOURS[name], opacity=opacity, transparent=opacity < 1),
            )
            root[name].set_transform(_translation(0, 0, z) @ _Y_TO_Z)
        root["ball"].set_object(
            g.Sphere(geo.ball_radius_m), g.MeshPhongMaterial(color=COLOURS["ball"], reflectivity=0.8)
        )
        root["ghost"].set_object(
            g.Sphere(geo.ball_radius_m), g.MeshPhongMaterial(color=COLOURS["ghost"], opacity=0.3, transparent=True)
        )
        # the current bar and the force arrow's shaft: unit shapes standing on z = 0 inside a
        # "scaled" node whose z scale is the quantity (a transform or an animated property)
        bar_x = geo.coil[0] + 0.008
        bar = root["current_bar"]
        bar.set_transform(_translation(bar_x, 0, geo.face_z_m))
        bar["scaled"]["box"].set_object(g.Box([0.006, 0.006, 1.0]), g.MeshLambertMaterial(color=COLOURS["bar"]))
        bar["scaled"]["box"].set_transform(_translation(0, 0, 0.5))
        root["current_scale"].set_object(
            g.Box([0.003, 0.003, BAR_HEIGHT_M]), g.MeshBasicMaterial(color=0xFFFFFF, opacity=0.35, transparent=True)
        )
        root["current_scale"].set_transform(_translation(bar_x + 0.006, 0, geo.face_z_m + BAR_HEIGHT_M / 2))
        force = root["force"]
        force["scaled"]["shaft"].set_object(g.Cylinder(1.0, 0.0012), g.MeshLambertMaterial(color=COLOURS["arrow"]))
        force["scaled"]["shaft"].set_transform(_translation(0, 0, 0.5) @ _Y_TO_Z)
        force["head"]["cone"].set_object(
            g.Cylinder(0.004, radiusTop=0.0, radiusBottom=0.003), g.MeshLambertMaterial(color=COLOURS["arrow"])
        )
        force["head"]["cone"].set_transform(_translation(0, 0, 0.002) @ _Y_TO_Z)
        for hidden in ("/Grid", "/Axes"):
            vis[hidden].set_property("visible", False)
        # meshcat's camera orbits the world origin: put the apparatus's middle there, and look at it
        # from the front from far enough to see it whole, coil top to post foot (y-up camera frame)
        top, bottom = max(geo.coil[2] + geo.coil[1], geo.core[2] + geo.core[1]), geo.post[2] - geo.post[1]
        root.set_transform(_translation(0, 0, -(top + bottom) / 2))
        vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [0.0, 0.0, CAMERA_DISTANCE_PER_M * (top - bottom)]
        )

    def pose(self, gap_m: float, ref_m: float, current_A: float):
        """(ball z, ghost z, bar scale, arrow base z, arrow length) for one instant."""
        geo = self.geometry
        z = float(geo.ball_z_m(gap_m))
        force = float(physics.magnetic_force_N(current_A, gap_m, self.params.km, self.params.min_gap_m))
        bar = max(min(current_A / BAR_FULL_SCALE_A, 1.0), 1e-4) * BAR_HEIGHT_M
        return z, float(geo.ball_z_m(ref_m)), bar, z + geo.ball_radius_m, max(force * ARROW_M_PER_N, 1e-5)

    def apply(self, target, gap_m, ref_m, current_A):
        """Set the moving parts on ``target`` (the visualizer, or an animation frame)."""
        z, ghost, bar, arrow_z, arrow = self.pose(gap_m, ref_m, current_A)
        root = target["maglev"]
        root["ball"].set_transform(_translation(0, 0, z))
        root["ghost"].set_transform(_translation(0, 0, ghost))
        root["force"].set_transform(_translation(0, 0, arrow_z))
        root["force"]["head"].set_transform(_translation(0, 0, arrow))
        if hasattr(target, "current_frame"):  # an animation frame: scale is a property track
            root["current_bar"]["scaled"].set_property("scale", "vector3", [1.0, 1.0, bar])
            root["force"]["scaled"].set_property("scale", "vector3", [1.0, 1.0, arrow])
        else:
            root["current_bar"]["scaled"].set_transform(np.diag([1.0, 1.0, bar, 1.0]))
            root["force"]["scaled"].set_transform(np.diag([1.0, 1.0, arrow, 1.0]))

    def text(self, lines: list[str]) -> None:
        """A panel beside the magnet with ``lines`` (the live view's numbers)."""
        g = self.g
        texture = g.GenericTexture(
            {"type": "_text", "text": " | ".join(lines), "font_size": 20, "font_face": "sans-serif"}
        )
        panel = self.vis["maglev"]["label"]
        panel.set_object(g.Box([0.12, 0.0005, 0.12]), g.MeshBasicMaterial(map=texture, transparent=True))
        panel.set_transform(_translation(0.0, 0.0, self.geometry.face_z_m + 0.05))
