"""The only module that imports PyBullet: client, static bodies, textures and rendering.

Every body is static and visual-only (the camera is kinematic, so no physics runs). Rendering
is pinned to TinyRenderer with shadows on, for generation and evaluation alike, so a dataset
and the rollouts that test on it see pixels made by the same renderer.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass

import cv2
import numpy as np

from lit_attention.sim.camera_robot import CameraIntrinsics, CameraRobot
from lit_attention.sim.lighting import Lighting


def _import_pybullet_quietly():
    """PyBullet prints its build time to stderr when it is imported, in every process (each
    rollout worker too): the import runs with file descriptor 2 on the null device."""
    import sys

    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to protect
        import pybullet

        return pybullet
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        os.close(null)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pybullet = _import_pybullet_quietly()

RENDERER = "tiny_renderer"
"""Recorded in every manifest; TinyRenderer runs on the CPU without a display."""


@dataclass(frozen=True)
class Mesh:
    """Triangle mesh with texture coordinates, in the body frame."""

    vertices: np.ndarray  # (V, 3)
    indices: np.ndarray  # (3T,)
    uvs: np.ndarray  # (V, 2)
    normals: np.ndarray  # (V, 3)


def mesh_visual(client: int, mesh: Mesh, rgba=(1, 1, 1, 1)) -> int:
    """A visual shape of ``mesh`` in ``client`` (textured by the body it is given to)."""
    return pybullet.createVisualShape(
        pybullet.GEOM_MESH,
        vertices=mesh.vertices.tolist(),
        indices=mesh.indices.tolist(),
        uvs=mesh.uvs.tolist(),
        normals=mesh.normals.tolist(),
        rgbaColor=list(rgba),
        physicsClientId=client,
    )


def prism_mesh(segments: int, size: tuple[float, float, float], top_scale: float = 1.0) -> Mesh:
    """A prism or cone with an elliptical base, centred on its bounding box.

    ``segments=32`` with ``top_scale=1`` is a cylinder, ``top_scale=0`` a cone and
    ``segments=6`` a hexagonal prism; ``size`` is the full extent along x, y and z.
    """
    rx, ry, height = size[0] / 2.0, size[1] / 2.0, size[2]
    angles = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    bottom_z, top_z = -height / 2.0, height / 2.0
    vertices, uvs, normals, indices = [], [], [], []

    def add(vertex, uv, normal) -> int:
        vertices.append(vertex)
        uvs.append(uv)
        normals.append(normal)
        return len(vertices) - 1

    # Side: one column of two vertices per angle (the seam duplicates the first column).
    # A cone's side is what the camera sees from above, so it takes the planar projection
    # from the top like the caps (the whole texture, seen from above); a prism's side wraps.
    slope = (1.0 - top_scale) * max(rx, ry) / max(height, 1e-9)
    columns = []
    for k, (cx, cy) in enumerate(ring):
        normal = np.array([cx, cy, slope]) / np.linalg.norm([cx, cy, slope])
        if top_scale == 0:
            low_uv, high_uv = [0.5 + cx / 2, 0.5 + cy / 2], [0.5, 0.5]
        else:
            low_uv, high_uv = [k / segments, 0.0], [k / segments, 1.0]
        low = add([rx * cx, ry * cy, bottom_z], low_uv, normal)
        high = add([top_scale * rx * cx, top_scale * ry * cy, top_z], high_uv, normal)
        columns.append((low, high))
    for (low0, high0), (low1, high1) in zip(columns[:-1], columns[1:], strict=True):
        indices += [low0, low1, high1, low0, high1, high0]
    # Caps (a cone has only the bottom one), textured by planar projection.
    caps = [(bottom_z, -1.0, 1.0)] + ([(top_z, 1.0, top_scale)] if top_scale > 0 else [])
    for z, direction, scale in caps:
        centre = add([0.0, 0.0, z], [0.5, 0.5], [0.0, 0.0, direction])
        rim = [
            add(
                [scale * rx * cx, scale * ry * cy, z],
                [0.5 + cx / 2, 0.5 + cy / 2],
                [0, 0, direction],
            )
            for cx, cy in ring
        ]
        for a, b in zip(rim[:-1], rim[1:], strict=True):
            indices += [centre, a, b] if direction > 0 else [centre, b, a]
    return Mesh(
        np.asarray(vertices, dtype=np.float64),
        np.asarray(indices, dtype=np.int32),
        np.asarray(uvs, dtype=np.float64),
        np.asarray(normals, dtype=np.float64),
    )


def sphere_mesh(diameter: float, rings: int = 16, segments: int = 32) -> Mesh:
    """A UV sphere textured by planar projection from above: the top view carries the whole
    texture (PyBullet's sphere primitive wraps it so the top shows only a pinched sliver)."""
    radius = diameter / 2.0
    vertices, uvs, normals, indices = [], [], [], []
    for i in range(rings + 1):
        theta = np.pi * i / rings  # from the top pole down
        for k in range(segments + 1):
            phi = 2.0 * np.pi * k / segments
            unit = np.array(
                [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
            )
            vertices.append(radius * unit)
            normals.append(unit)
            uvs.append([0.5 + unit[0] / 2, 0.5 + unit[1] / 2])
    width = segments + 1
    for i in range(rings):
        for k in range(segments):
            a, b = i * width + k, (i + 1) * width + k
            indices += [a, b, b + 1, a, b + 1, a + 1]
    return Mesh(
        np.asarray(vertices), np.asarray(indices, np.int32), np.asarray(uvs), np.asarray(normals)
    )


def box_mesh(size: tuple[float, float, float]) -> Mesh:
    """A box whose six faces each carry the whole texture (PyBullet's box primitive maps only
    part of it per face, which would hide the target texture's asymmetry)."""
    half = np.asarray(size, dtype=np.float64) / 2.0
    vertices, uvs, normals, indices = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            u_axis, v_axis = [a for a in range(3) if a != axis]
            if sign < 0:
                u_axis, v_axis = v_axis, u_axis  # keep the winding counter-clockwise outside
            first = len(vertices)
            for u, v in ((0, 0), (1, 0), (1, 1), (0, 1)):
                corner = normal * half
                corner[u_axis] = (2 * u - 1) * half[u_axis]
                corner[v_axis] = (2 * v - 1) * half[v_axis]
                vertices.append(corner)
                uvs.append([u, v])
                normals.append(normal)
            indices += [first, first + 1, first + 2, first, first + 2, first + 3]
    return Mesh(
        np.asarray(vertices), np.asarray(indices, np.int32), np.asarray(uvs), np.asarray(normals)
    )


class BulletWorld:
    """One PyBullet DIRECT client holding static bodies, textures and a camera."""

    def __init__(self, intrinsics: CameraIntrinsics, supersample: int = 1):
        if supersample < 1:
            raise ValueError(f"supersample must be an integer >= 1, got {supersample}")
        self.intrinsics = intrinsics
        self.supersample = supersample
        self.lighting = Lighting()  # the project's light (:mod:`lit_attention.sim.lighting`)
        self.client = pybullet.connect(pybullet.DIRECT)
        self._projection = pybullet.computeProjectionMatrixFOV(
            intrinsics.fov_deg,
            intrinsics.width / intrinsics.height,
            intrinsics.near,
            intrinsics.far,
            physicsClientId=self.client,
        )
        self._texture_dir = tempfile.TemporaryDirectory(prefix="lit_attention_textures_")
        self._texture_count = 0

    # --- bodies -------------------------------------------------------------------------
    def load_texture(self, image: np.ndarray) -> int:
        """Upload an RGB uint8 texture; returns its PyBullet id."""
        path = os.path.join(self._texture_dir.name, f"texture_{self._texture_count}.png")
        self._texture_count += 1
        cv2.imwrite(path, np.ascontiguousarray(image[:, :, ::-1]))
        return pybullet.loadTexture(path, physicsClientId=self.client)

    def add_box(
        self, size, position, yaw=0.0, rgba=(1, 1, 1, 1), texture: int | None = None
    ) -> int:
        shape = pybullet.createVisualShape(
            pybullet.GEOM_BOX,
            halfExtents=[s / 2.0 for s in size],
            rgbaColor=list(rgba),
            physicsClientId=self.client,
        )
        return self._add_body(shape, position, yaw, texture)

    def add_sphere(self, diameter, position, yaw=0.0, rgba=(1, 1, 1, 1), texture=None) -> int:
        shape = pybullet.createVisualShape(
            pybullet.GEOM_SPHERE,
            radius=diameter / 2.0,
            rgbaColor=list(rgba),
            physicsClientId=self.client,
        )
        return self._add_body(shape, position, yaw, texture)

    def add_mesh(self, mesh: Mesh, position, yaw=0.0, rgba=(1, 1, 1, 1), texture=None) -> int:
        return self._add_body(mesh_visual(self.client, mesh, rgba), position, yaw, texture)

    def _add_body(self, shape: int, position, yaw: float, texture: int | None) -> int:
        if shape < 0:
            raise RuntimeError("PyBullet could not create a visual shape")
        body = pybullet.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=shape,
            basePosition=list(position),
            baseOrientation=pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            physicsClientId=self.client,
        )
        if texture is not None:
            pybullet.changeVisualShape(
                body,
                -1,
                textureUniqueId=texture,
                rgbaColor=[1, 1, 1, 1],
                physicsClientId=self.client,
            )
        return body

    def set_texture(self, body: int, texture: int) -> None:
        """Give ``body`` another texture (loaded by :meth:`load_texture`)."""
        pybullet.changeVisualShape(body, -1, textureUniqueId=texture, physicsClientId=self.client)

    def move(self, body: int, position, yaw: float = 0.0) -> None:
        pybullet.resetBasePositionAndOrientation(
            body,
            list(position),
            pybullet.getQuaternionFromEuler([0.0, 0.0, yaw]),
            physicsClientId=self.client,
        )

    def remove(self, body: int) -> None:
        pybullet.removeBody(body, physicsClientId=self.client)

    # --- rendering ----------------------------------------------------------------------
    def render(self, camera: CameraRobot, segmentation: bool = False):
        """RGB uint8 ``(H, W, 3)``; with ``segmentation`` also the body-id mask ``(H, W)``."""
        k = self.supersample
        width, height = self.intrinsics.width * k, self.intrinsics.height * k
        flags = 0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK
        _, _, rgba, _, mask = pybullet.getCameraImage(
            width,
            height,
            viewMatrix=camera.view_matrix(),
            projectionMatrix=self._projection,
            shadow=1,
            **self.lighting.camera_image_args(),
            renderer=pybullet.ER_TINY_RENDERER,
            flags=flags,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
        if k > 1:
            rgb = cv2.resize(
                rgb, (self.intrinsics.width, self.intrinsics.height), interpolation=cv2.INTER_AREA
            )
        rgb = np.ascontiguousarray(rgb)
        if not segmentation:
            return rgb
        mask = np.asarray(mask, dtype=np.int32).reshape(height, width)[k // 2 :: k, k // 2 :: k]
        return rgb, mask

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)
        self.client = None
        self._texture_dir.cleanup()

    def __del__(self):
        with contextlib.suppress(Exception):  # interpreter shutdown may have torn pybullet down
            self.close()
