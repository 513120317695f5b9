"""PyBullet physics of the disc insertion task: a Franka Panda, the disc it holds, static bodies.

With :mod:`lit_attention.sim.bullet` the only module that touches PyBullet (it reuses that
module's quietly imported ``pybullet``). Everything here lives in a :class:`BulletWorld`'s
client, so the arm, the disc and the peg are rendered by the same TinyRenderer as the reaching
scenes. Unlike that world's visual-only bodies these collide: the arm is position-controlled
at 240 Hz under gravity, the disc hangs from the hand by a fixed constraint (so it can never
drop) and collides with the peg and the table, which are static bodies with collision shapes.
Poses are world-frame positions and rotation matrices; PyBullet's quaternions stay in here.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass

import numpy as np
import pybullet_data

from lit_attention.sim.bullet import BulletWorld, Mesh, mesh_visual, prism_mesh, pybullet
from lit_attention.sim.camera_robot import matrix_to_euler

PANDA_DIRECTORY = "franka_panda"
"""The Panda shipped with ``pybullet_data`` (no download): ``panda.urdf`` and its meshes."""
COARSE_LINKS = "123456"
"""Links drawn with their collision meshes instead of their visual ones (300 instead of
12,000-22,000 triangles each). The wrist camera never sees them, only their shadows, and
TinyRenderer drew their full meshes in 43 of every 56 ms of a frame."""
ARM_JOINTS = tuple(range(7))
"""Indices of the Panda's seven revolute joints (panda_joint1..7)."""
FINGER_JOINTS = (9, 10)
"""The two prismatic finger joints (0..0.04 m each)."""
GRASP_LINK = 11
"""``panda_grasptarget``: the point between the fingertips, z along the fingers."""
PHYSICS_HZ = 240
"""PyBullet's default time step (1/240 s), at which its solver is tuned."""
GRAVITY = -9.81
POSITION_GAIN, VELOCITY_GAIN = 0.1, 1.0
"""PyBullet's default joint gains. The targets are interpolated over each step and carry
their velocity, so the disc tracks within 2 mm; gains from 0.05 to 0.5 made no difference."""
FINGER_FORCE, FINGER_TRAVEL = 20.0, 0.04  # the finger joints' effort (N) and travel (m)
IK_ITERATIONS = 50
"""Iterations of each IK solve. PyBullet's solver rarely reaches the residual threshold, so
its cost grows with this cap: over 12 expert episodes 50 tracked the commanded disc as well as
200 (largest error 1.59 against 1.60 mm) at a quarter of the cost; 30 left 3.5 mm."""
IK_THRESHOLD = 1e-6
"""IK stops when its residual is below this (m)."""
RESET_IK_PASSES = 10
"""Reset solves IK this many times, each from the last solution, to place the arm exactly."""
DISC_MASS = 0.5
"""Mass of the disc (kg), a steel part. The solver needs the weight: a 50 g disc pressed
between the stiff arm and the static peg sank 1 cm into the peg's top; at 0.5 kg, 2 mm."""
CONSTRAINT_FORCE = 1000.0
"""Largest force of the hand-disc constraint (N): far above what the joints can push with."""
FRICTION = 1.0
"""The disc's lateral friction (Bullet multiplies it by the peg's and the table's 0.5). At
PyBullet's default a disc pressed onto the peg's edge slid off it sideways."""
MESH_SEGMENTS = 32
"""Segments of the peg's and the disc's visual meshes."""


@dataclass(frozen=True)
class Ring:
    """A flat ring (the disc with its centred hole), centred on its mid-plane, axis along z."""

    inner_radius: float
    outer_radius: float
    thickness: float
    segments: int = 16
    """Boxes of the collision ring: its hole is a polygon whose inradius is ``inner_radius``."""


def ring_mesh(ring: Ring, segments: int = MESH_SEGMENTS) -> Mesh:
    """Visual mesh of ``ring``: strips of quads for the outer and inner walls and the faces."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    circle = np.stack([np.cos(angles), np.sin(angles), 0.0 * angles], axis=-1)
    up, z = np.array([0.0, 0.0, ring.thickness / 2.0]), np.broadcast_to([0, 0, 1.0], circle.shape)
    outer, inner = ring.outer_radius * circle, ring.inner_radius * circle
    strips = [(outer - up, outer + up, circle), (inner + up, inner - up, -circle),
              (outer + up, inner + up, z), (inner - up, outer - up, -z)]  # fmt: skip
    vertices, normals, indices, row = [], [], [], segments + 1
    for low, high, normal in strips:  # each quad counter-clockwise seen from outside
        first = len(vertices)
        vertices, normals = [*vertices, *low, *high], [*normals, *normal, *normal]
        for k in range(first, first + segments):
            indices += [k, k + 1, k + row + 1, k, k + row + 1, k + row]
    vertices = np.asarray(vertices)
    uvs = 0.5 + vertices[:, :2] / (2.0 * ring.outer_radius)
    return Mesh(vertices, np.asarray(indices, np.int32), uvs, np.asarray(normals))


def _quaternion(rotation: np.ndarray) -> list[float]:
    """PyBullet quaternion ``(x, y, z, w)`` of a rotation matrix."""
    return list(pybullet.getQuaternionFromEuler(matrix_to_euler(rotation).tolist()))


def _matrix(quaternion) -> np.ndarray:
    return np.asarray(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)


def _static_body(world: BulletWorld, collision: int, visual: int, position, texture) -> int:
    """One body that is seen *and* collides: a collision-only body would still be drawn
    (faintly) by TinyRenderer, and the BulletWorld's own bodies are visual only."""
    body = pybullet.createMultiBody(0, collision, visual, list(position),
                                    physicsClientId=world.client)  # fmt: skip
    if texture is not None:
        pybullet.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1],
                                   physicsClientId=world.client)  # fmt: skip
    return body


def add_static_box(world: BulletWorld, size, position, rgba=(1, 1, 1, 1), texture=None) -> int:
    """A static box (the table top) that the disc cannot pass through."""
    half, client = [s / 2.0 for s in size], world.client
    visual = pybullet.createVisualShape(
        pybullet.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=client
    )
    collision = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half,
                                              physicsClientId=client)  # fmt: skip
    return _static_body(world, collision, visual, position, texture)


def add_static_cylinder(
    world: BulletWorld, radius: float, height: float, position, rgba=(1, 1, 1, 1), texture=None
) -> int:
    """A static upright cylinder (the peg), drawn with the project's prism mesh."""
    mesh = prism_mesh(MESH_SEGMENTS, (2 * radius, 2 * radius, height))
    collision = pybullet.createCollisionShape(
        pybullet.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=world.client
    )
    visual = mesh_visual(world.client, mesh, rgba)
    return _static_body(world, collision, visual, position, texture)


def _ring_body(world: BulletWorld, ring: Ring, rgba) -> int:
    """The disc: a ring mesh to see, a ring of boxes to collide (PyBullet collides convex
    shapes reliably, a concave mesh of a dynamic body not at all)."""
    client, n = world.client, ring.segments
    width = 2.0 * ring.outer_radius * np.tan(np.pi / n)  # boxes overlap, no gap at the rim
    depth = ring.outer_radius - ring.inner_radius
    middle = ring.inner_radius + depth / 2.0
    angles = 2.0 * np.pi * np.arange(n) / n
    collision = pybullet.createCollisionShapeArray(
        shapeTypes=[pybullet.GEOM_BOX] * n,
        halfExtents=[[depth / 2.0, width / 2.0, ring.thickness / 2.0]] * n,
        collisionFramePositions=[[middle * np.cos(a), middle * np.sin(a), 0.0] for a in angles],
        collisionFrameOrientations=[pybullet.getQuaternionFromEuler([0, 0, a]) for a in angles],
        physicsClientId=client,
    )
    visual = mesh_visual(client, ring_mesh(ring), rgba)
    body = pybullet.createMultiBody(DISC_MASS, collision, visual, physicsClientId=client)
    pybullet.changeDynamics(body, -1, lateralFriction=FRICTION, physicsClientId=client)
    return body


def _coarse_panda_urdf(directory: str) -> str:
    """A copy of the Panda's URDF in ``directory`` whose :data:`COARSE_LINKS` are drawn with
    their collision meshes; every mesh path is made absolute."""
    source = os.path.join(pybullet_data.getDataPath(), PANDA_DIRECTORY)
    with open(os.path.join(source, "panda.urdf")) as file:
        text = file.read()
    text = re.sub(
        rf"meshes/visual/link([{COARSE_LINKS}])\.obj", r"meshes/collision/link\1.obj", text
    )
    text = text.replace("package://", source + os.sep)
    path = os.path.join(directory, "panda.urdf")
    with open(path, "w") as file:
        file.write(text)
    return path


def touching(world: BulletWorld, body_a: int, body_b: int) -> bool:
    """Whether the two bodies had a contact point in the last simulation step."""
    return bool(pybullet.getContactPoints(body_a, body_b, physicsClientId=world.client))


class PandaArm:
    """A fixed-base Panda holding a :class:`Ring` rigidly between its fingertips.

    The disc's frame has its z along the ring's axis, pointing away from the hand (up when the
    hand points down); the grasp frame's z points along the fingers, so the disc frame is the
    grasp frame turned half a turn about its x axis, at its origin. IK places the grasp frame;
    the joints follow in position control, within the URDF's limits.
    """

    DISC_IN_GRASP = np.diag([1.0, -1.0, -1.0])
    """Rotation of the disc frame in the grasp frame (half a turn about x)."""

    def __init__(self, world: BulletWorld, base_position, ring: Ring, rgba, finger_opening: float):
        self.world = world
        client = world.client
        pybullet.setGravity(0.0, 0.0, GRAVITY, physicsClientId=client)
        pybullet.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=client)
        with tempfile.TemporaryDirectory(prefix="lit_attention_panda_") as directory:
            self.body = pybullet.loadURDF(
                _coarse_panda_urdf(directory),
                list(base_position),
                useFixedBase=True,
                physicsClientId=client,
            )
        infos = [pybullet.getJointInfo(self.body, j, physicsClientId=client) for j in ARM_JOINTS]
        self.lower = np.array([info[8] for info in infos])
        self.upper = np.array([info[9] for info in infos])
        self.efforts = np.array([info[10] for info in infos])
        self.finger_opening = finger_opening
        self.disc = _ring_body(world, ring, rgba)
        for link in range(-1, pybullet.getNumJoints(self.body, physicsClientId=client)):
            pybullet.setCollisionFilterPair(
                self.body, self.disc, link, -1, 0, physicsClientId=client
            )
        self.constraint = pybullet.createConstraint(
            self.body,
            GRASP_LINK,
            self.disc,
            -1,
            pybullet.JOINT_FIXED,
            [0, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
            parentFrameOrientation=_quaternion(self.DISC_IN_GRASP),
            physicsClientId=client,
        )
        pybullet.changeConstraint(
            self.constraint, maxForce=CONSTRAINT_FORCE, physicsClientId=client
        )

    # --- kinematics ---------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        states = pybullet.getJointStates(self.body, ARM_JOINTS, physicsClientId=self.world.client)
        return np.array([state[0] for state in states])

    def grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of the grasp frame (from the joints, not the disc)."""
        state = pybullet.getLinkState(
            self.body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.world.client
        )
        return np.asarray(state[4]), _matrix(state[5])

    def held_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the hand holds the disc frame, from the joints (what the wrist camera is
        fixed to; the disc body follows it through the constraint)."""
        position, rotation = self.grasp_pose()
        return position, rotation @ self.DISC_IN_GRASP

    def disc_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of the disc body itself (what the peg stops)."""
        position, quaternion = pybullet.getBasePositionAndOrientation(
            self.disc, physicsClientId=self.world.client
        )
        return np.asarray(position), _matrix(quaternion)

    def inverse_kinematics(self, disc_position, disc_rotation) -> np.ndarray:
        """Joint angles that put the disc frame at the given pose, clipped to the limits;
        the null space pulls towards the current posture, so successive solutions stay on
        one branch of the arm."""
        grasp_rotation = np.asarray(disc_rotation) @ self.DISC_IN_GRASP.T
        current = self.joint_positions()
        solution = pybullet.calculateInverseKinematics(
            self.body,
            GRASP_LINK,
            list(disc_position),
            _quaternion(grasp_rotation),
            lowerLimits=[*self.lower, 0.0, 0.0],
            upperLimits=[*self.upper, FINGER_TRAVEL, FINGER_TRAVEL],
            jointRanges=[*(self.upper - self.lower), FINGER_TRAVEL, FINGER_TRAVEL],
            restPoses=[*current, self.finger_opening, self.finger_opening],
            maxNumIterations=IK_ITERATIONS,
            residualThreshold=IK_THRESHOLD,
            physicsClientId=self.world.client,
        )
        return np.clip(np.asarray(solution[: len(ARM_JOINTS)]), self.lower, self.upper)

    # --- motion -------------------------------------------------------------------------
    def reset(self, disc_position, disc_rotation, rest_pose) -> None:
        """Teleport the arm (at rest) so the disc is at the given pose; the disc follows."""
        self._set_joints(np.asarray(rest_pose, dtype=np.float64))
        for _ in range(RESET_IK_PASSES):
            self._set_joints(self.inverse_kinematics(disc_position, disc_rotation))
        position, grasp_rotation = self.grasp_pose()
        pybullet.resetBasePositionAndOrientation(
            self.disc,
            list(position),
            _quaternion(grasp_rotation @ self.DISC_IN_GRASP),
            physicsClientId=self.world.client,
        )
        pybullet.resetBaseVelocity(self.disc, [0, 0, 0], [0, 0, 0],
                                   physicsClientId=self.world.client)  # fmt: skip
        self._target = self.joint_positions()
        self._command(self._target)

    def _set_joints(self, angles: np.ndarray) -> None:
        client = self.world.client
        for joint, angle in zip(ARM_JOINTS, angles, strict=True):
            pybullet.resetJointState(self.body, joint, float(angle), 0.0, physicsClientId=client)
        for joint in FINGER_JOINTS:  # closed on the rim, for the picture: the constraint holds
            pybullet.resetJointState(self.body, joint, self.finger_opening, 0.0,
                                     physicsClientId=client)  # fmt: skip
        pybullet.setJointMotorControlArray(
            self.body,
            list(FINGER_JOINTS),
            pybullet.POSITION_CONTROL,
            targetPositions=[self.finger_opening] * len(FINGER_JOINTS),
            forces=[FINGER_FORCE] * len(FINGER_JOINTS),
            physicsClientId=client,
        )

    def _command(self, angles: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Position control of the arm's joints, at most their URDF efforts."""
        if velocities is None:
            velocities = np.zeros(len(ARM_JOINTS))
        pybullet.setJointMotorControlArray(
            self.body,
            list(ARM_JOINTS),
            pybullet.POSITION_CONTROL,
            targetPositions=angles.tolist(),
            targetVelocities=velocities.tolist(),
            forces=self.efforts.tolist(),
            positionGains=[POSITION_GAIN] * len(ARM_JOINTS),
            velocityGains=[VELOCITY_GAIN] * len(ARM_JOINTS),
            physicsClientId=self.world.client,
        )

    def move_towards(self, disc_position, disc_rotation, seconds: float) -> None:
        """Solve IK once for the target disc pose, then simulate ``seconds`` of position
        control towards it (contacts may stop the arm short of it)."""
        target = self.inverse_kinematics(disc_position, disc_rotation)
        start, substeps = self._target, round(seconds * PHYSICS_HZ)
        velocity = (target - start) / seconds
        for i in range(1, substeps + 1):
            self._command(start + (target - start) * (i / substeps), velocity)
            pybullet.stepSimulation(physicsClientId=self.world.client)
        self._target = target
