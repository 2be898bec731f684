"""The robot drawn from its MuJoCo model: one triangle mesh per geom, in its body's frame.

Primitive geoms (box, sphere, capsule, cylinder, ellipsoid) are meshed by
:mod:`trimesh.creation` from MuJoCo's sizes (half-extents, radius, half-length along the
geom's z axis); mesh geoms use the model's own vertices and faces. Planes and other
non-solid types are skipped. A geom's mesh is placed by the geom's pose in its body
frame; the page moves the bodies with the replayed ``qpos``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray

_G = mujoco.mjtGeom


@dataclass(frozen=True)
class GeomShape:
    """One drawable geom.

    Attributes:
        name: geom name (or ``geom<i>``).
        body: id of the body it is fixed to.
        vertices: mesh vertices in the geom frame [m], shape (v, 3).
        faces: triangles (indices into ``vertices``), shape (f, 3).
        position: geom origin in the body frame [m], shape (3,).
        quaternion: geom orientation in the body frame (w, x, y, z), shape (4,).
        rgb: colour, 0..255 each.
    """

    name: str
    body: int
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    rgb: tuple[int, int, int]


def _primitive(kind: int, size: NDArray[np.float64]) -> trimesh.Trimesh | None:
    if kind == _G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * size)
    if kind == _G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == _G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=(16, 16))
    if kind == _G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    if kind == _G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
        return mesh
    return None


def robot_shapes(model: mujoco.MjModel) -> list[GeomShape]:
    """Drawable geoms of every body but the world (see module docstring)."""
    shapes = []
    for i in range(model.ngeom):
        body = int(model.geom_bodyid[i])
        if body == 0:
            continue
        kind = int(model.geom_type[i])
        if kind == _G.mjGEOM_MESH:
            mesh_id = int(model.geom_dataid[i])
            v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
            f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
            vertices = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=float)
            faces = np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.int64)
        else:
            mesh = _primitive(kind, np.asarray(model.geom_size[i], dtype=float))
            if mesh is None:
                continue
            vertices = np.asarray(mesh.vertices, dtype=float)
            faces = np.asarray(mesh.faces, dtype=np.int64)
        mat = int(model.geom_matid[i])
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[i]
        rgb = tuple(round(255 * float(c)) for c in rgba[:3])
        shapes.append(
            GeomShape(
                name=model.geom(i).name or f"geom{i}",
                body=body,
                vertices=vertices,
                faces=faces,
                position=np.asarray(model.geom_pos[i], dtype=float).copy(),
                quaternion=np.asarray(model.geom_quat[i], dtype=float).copy(),
                rgb=(rgb[0], rgb[1], rgb[2]),
            )
        )
    return shapes
