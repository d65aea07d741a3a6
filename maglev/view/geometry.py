"""The scene's sizes and places, read from the compiled MJCF model by name, at true scale [m].

The electromagnet's core and coil, the post and the ball; the ball's centre height for a gap x_b
is ``z_rest + axis_z·(x_b − x_ref)`` (the slide joint's position is the gap), so its top lies x_b
below the magnet's face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglev.twin.params import BALL_BODY, BALL_GEOM, COIL_GEOM, CORE_GEOM, GAP_JOINT, POST_GEOM


@dataclass(frozen=True)
class SceneGeometry:
    """The sizes and places meshcat draws, read from the model (metres)."""

    core: tuple  # (radius, half-length, centre z)
    coil: tuple
    post: tuple
    ball_radius_m: float
    ball_rest_z_m: float  # the ball's centre with the joint at its reference
    joint_ref_m: float
    joint_axis_z: float

    @classmethod
    def from_model(cls, model) -> SceneGeometry:
        def cylinder(name):
            geom = model.geom(name)
            return float(geom.size[0]), float(geom.size[1]), float(geom.pos[2])

        joint = model.joint(GAP_JOINT)
        return cls(
            core=cylinder(CORE_GEOM),
            coil=cylinder(COIL_GEOM),
            post=cylinder(POST_GEOM),
            ball_radius_m=float(model.geom(BALL_GEOM).size[0]),
            ball_rest_z_m=float(model.body(BALL_BODY).pos[2]),
            joint_ref_m=float(model.qpos0[joint.qposadr[0]]),
            joint_axis_z=float(joint.axis[2]),
        )

    def ball_z_m(self, gap_m):
        """The ball's centre height for a gap (the slide joint's position is the gap)."""
        return self.ball_rest_z_m + self.joint_axis_z * (np.asarray(gap_m) - self.joint_ref_m)

    @property
    def face_z_m(self) -> float:
        return self.core[2] - self.core[1]


def _translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


# meshcat's cylinders lie along y; the model's along z
_Y_TO_Z = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
