"""The Rerun archetypes that draw one MuJoCo geom of the arm."""

from __future__ import annotations

import numpy as np
import rerun as rr

from .kinematics import quat_rotate, wxyz_to_xyzw


def draw_geom(geom, rgba: np.ndarray) -> list:
    """The Rerun archetypes of one MuJoCo geom, in its body's frame."""
    quat = wxyz_to_xyzw(geom.quat)
    size = geom.size
    if geom.kind == "capsule":  # Rerun's capsule starts at its translation and runs along +Z
        axis = quat_rotate(geom.quat, np.array([0.0, 0.0, size[1]]))
        start = geom.pos - axis
        return [
            rr.Capsules3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                translations=[start],
                quaternions=[quat],
                colors=[rgba],
            )
        ]
    if geom.kind == "cylinder":
        return [
            rr.Cylinders3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    if geom.kind == "box":
        return [
            rr.Boxes3D(
                half_sizes=[size],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    if geom.kind in ("sphere", "ellipsoid"):
        half = [size[0]] * 3 if geom.kind == "sphere" else size
        return [
            rr.Ellipsoids3D(
                half_sizes=[half],
                centers=[geom.pos],
                quaternions=[quat],
                colors=[rgba],
                fill_mode="solid",
            )
        ]
    # a mesh: its own frame, posed by a static transform on the same entity
    return [
        rr.Transform3D(translation=geom.pos, quaternion=quat),
        rr.Mesh3D(vertex_positions=geom.vertices, triangle_indices=geom.faces, albedo_factor=rgba),
    ]
