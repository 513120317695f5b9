"""The kinematic camera "robot": a free-flying pinhole camera teleported every 50 ms step.

As in the thesis (section 4.3.1) the arm is removed and only the wrist camera remains; its pose
is a world-frame position plus Euler angles, integrated as ``pos += dt * v`` and
``euler += dt * r``. Rotations use PyBullet's Euler convention (``R = Rz(yaw) Ry(pitch)
Rx(roll)``). The camera frame is OpenGL's: x right, y up, looking along -z, so the zero
orientation looks straight down with the image's up along world +y.

This module is NumPy only; :mod:`lit_attention.sim.bullet` renders what it describes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STEP_SECONDS = 0.05
"""Control period: the demonstrations and rollouts run at 20 Hz (original code: dt = 0.05 s)."""


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles into [-pi, pi) (original code: rotation deltas are wrapped this way)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def euler_to_matrix(euler: np.ndarray) -> np.ndarray:
    """Rotation matrix of PyBullet Euler angles ``(roll, pitch, yaw)``: ``Rz @ Ry @ Rx``."""
    roll, pitch, yaw = (float(a) for a in euler)
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_euler(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` (pitch in [-pi/2, pi/2])."""
    pitch = np.arcsin(np.clip(-rotation[2, 0], -1.0, 1.0))
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([roll, pitch, yaw])


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics shared by rendering and by the projection of the target pixel.

    ``fov_deg`` is the vertical field of view (PyBullet's convention); pixels are square.
    """

    width: int = 128
    height: int = 96
    fov_deg: float = 60.0
    near: float = 0.01
    far: float = 10.0

    @property
    def focal_pixels(self) -> float:
        """Focal length in pixels (the same along x and y)."""
        return 0.5 * self.height / np.tan(np.deg2rad(self.fov_deg) / 2.0)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixels ``(x, y)`` of camera-frame points ``(..., 3)``; NaN behind the camera."""
        points = np.asarray(points_camera, dtype=np.float64)
        depth = -points[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = 0.5 * self.width + self.focal_pixels * points[..., 0] / depth
            y = 0.5 * self.height - self.focal_pixels * points[..., 1] / depth
        pixels = np.stack([x, y], axis=-1)
        pixels[depth <= 0] = np.nan
        return pixels

    def to_dict(self) -> dict[str, float]:
        return {
            "width": self.width,
            "height": self.height,
            "fov_deg": self.fov_deg,
            "near": self.near,
            "far": self.far,
        }


class CameraRobot:
    """A camera pose integrated from world-frame velocity/rotation actions."""

    def __init__(self, position: np.ndarray, euler: np.ndarray, dt: float = STEP_SECONDS):
        self.dt = dt
        self.position = np.asarray(position, dtype=np.float64).copy()
        self.euler = np.asarray(euler, dtype=np.float64).copy()

    @property
    def pose(self) -> np.ndarray:
        """``[x, y, z, roll, pitch, yaw]``."""
        return np.concatenate([self.position, self.euler])

    @property
    def rotation(self) -> np.ndarray:
        return euler_to_matrix(self.euler)

    def teleport(self, position: np.ndarray, euler: np.ndarray | None = None) -> None:
        self.position = np.asarray(position, dtype=np.float64).copy()
        if euler is not None:
            self.euler = np.asarray(euler, dtype=np.float64).copy()

    def apply(self, action: np.ndarray) -> None:
        """Integrate one step of ``action = [v(3), r(3)]`` (world frame)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (6,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 6 finite numbers [v(3), r(3)], got {action!r}")
        self.position = self.position + self.dt * action[:3]
        self.euler = self.euler + self.dt * action[3:]

    def mounted(self, offset: np.ndarray, rotation: np.ndarray) -> CameraRobot:
        """The camera that sits ``offset`` (m) from this one and is turned by ``rotation``
        (3x3), both in this camera's frame: this pose seen through a mounting error."""
        own = self.rotation
        position = self.position + own @ np.asarray(offset, dtype=np.float64)
        return CameraRobot(position, matrix_to_euler(own @ rotation), self.dt)

    def to_camera_frame(self, points_world: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` expressed in the camera frame."""
        return (np.asarray(points_world) - self.position) @ self.rotation

    def view_matrix(self) -> list[float]:
        """OpenGL view matrix (column-major, 16 floats) for this pose."""
        rotation_t = self.rotation.T
        view = np.eye(4)
        view[:3, :3] = rotation_t
        view[:3, 3] = -rotation_t @ self.position
        return view.T.reshape(-1).tolist()

    def relative_pose(self, target_position: np.ndarray, target_euler: np.ndarray) -> np.ndarray:
        """Target pose in the camera frame: position (3) and Euler angles of R_cam^T R_target."""
        position = self.to_camera_frame(target_position)
        orientation = matrix_to_euler(self.rotation.T @ euler_to_matrix(target_euler))
        return np.concatenate([position, orientation])
