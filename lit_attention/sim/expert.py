"""The demonstrator: velocity/rotation labels with slow-down, then backtrack data.

Labels (original code, DESIGN section 3), with ``d = target_point - position``:

- far away (``|d| > 0.11 m``): ``v = d / |d|`` (5 cm a step) and
  ``r = wrap(target_euler - euler) / |d|``, so orientation converges with position;
- inside the slow-down radius: ``v = d / (3 dt)`` and ``r = wrap(...) / (3 dt)``, so each
  step covers a third of what is left;
- arrived within 2 mm: a zero label. The camera is then pushed along the initial
  start-to-target direction by ``U(0.03, 0.05) m`` through the slow-down rule (so 1-1.7 cm
  past the target), and the frames back to the target are recorded as backtrack data.

Drift correction (DART, beyond the thesis): with ``noise > 0`` the camera *executes* the label
plus Gaussian noise whose standard deviation is ``noise`` times the label's norm, for the
translation and the rotation separately, while the *recorded* label stays the clean expert
label at the state actually visited. The demonstrations then cover the states a policy that
errs a little drifts into, labelled with the way back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lit_attention import keys
from lit_attention.sim.camera_robot import STEP_SECONDS, wrap_angle
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.scenes import TARGET_EULER, EpisodeSpec

SLOWDOWN_RADIUS = STEP_SECONDS + 0.06  # 0.11 m = dt + 0.06 (original code)
ARRIVAL_TOLERANCE = 0.002  # 2 mm arrival precision (original code)
SLOWDOWN_DIVISOR = 3.0  # inside the radius each step covers a third of the rest (original)
PUSH_RANGE = (0.03, 0.05)  # length of the push past the target, m (original code)
MAX_STEPS = 200  # safety cap on one approach; the expert converges in about 29 steps
MAX_NOISE = 1.0  # the largest relative DART noise: a std as large as the label itself


def in_slowdown_radius(camera_positions: np.ndarray, target_point: np.ndarray) -> np.ndarray:
    """Which camera positions ``(N, 3)`` the expert labels with its slow-down rule, bool (N,)."""
    return np.linalg.norm(camera_positions - target_point, axis=-1) <= SLOWDOWN_RADIUS


def expert_action(
    position: np.ndarray, euler: np.ndarray, target_position: np.ndarray, target_euler=TARGET_EULER
) -> np.ndarray:
    """The expert's ``[v(3), r(3)]`` label for a camera pose (world frame)."""
    delta = np.asarray(target_position, dtype=np.float64) - position
    distance = float(np.linalg.norm(delta))
    rotation = wrap_angle(np.asarray(target_euler, dtype=np.float64) - euler)
    if distance <= ARRIVAL_TOLERANCE:
        return np.zeros(6)
    if distance > SLOWDOWN_RADIUS:
        return np.concatenate([delta / distance, rotation / distance])
    scale = 1.0 / (SLOWDOWN_DIVISOR * STEP_SECONDS)
    return np.concatenate([delta * scale, rotation * scale])


def perturbed(label: np.ndarray, noise: float, rng: np.random.Generator | None) -> np.ndarray:
    """The action the camera executes for ``label`` under relative DART noise ``noise``: each
    velocity component gets Gaussian noise of std ``noise * |v|``, each rotation component
    std ``noise * |r|``. No noise (``0``) returns the label and draws nothing."""
    if noise == 0.0:
        return label
    if rng is None:
        raise ValueError("expert noise needs a random generator")
    scale = noise * np.repeat([np.linalg.norm(label[:3]), np.linalg.norm(label[3:])], 3)
    return label + rng.normal(size=6) * scale


class ExpertPolicy:
    """The expert as a policy (anything that acts): the label at the observed camera pose for
    the observed target point.

    It reads the privileged camera pose and target point, so it serves as the analytic
    labeller of DAgger and as a reference in rollouts, never as a learnt controller.
    """

    def reset(self) -> None:
        pass

    def act(self, observation: dict) -> np.ndarray:
        pose = np.asarray(observation[keys.CAMERA_POSE], dtype=np.float64)
        target = np.asarray(observation[keys.TARGET_POINT], dtype=np.float64)
        return expert_action(pose[:3], pose[3:], target)


@dataclass
class Demonstration:
    """Per-sample records of one demonstration, in the order they were recorded."""

    samples: list[dict] = field(default_factory=list)
    steps_to_arrival: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        """Stack the samples into the cache's per-sample arrays (without ``demo_index``)."""
        out = {
            keys.IMAGE: np.stack([s[keys.IMAGE] for s in self.samples]),
            keys.ACTION: np.stack([s[keys.ACTION] for s in self.samples]).astype(np.float32),
            keys.STEP_INDEX: np.arange(len(self.samples), dtype=np.int32),
            keys.IS_BACKTRACK: np.array([s[keys.IS_BACKTRACK] for s in self.samples], bool),
        }
        for key in (keys.RELATIVE_POSE, keys.TARGET_PIXEL, keys.CAMERA_POSE):
            out[key] = np.stack([s[key] for s in self.samples]).astype(np.float32)
        return out


def _label(env: ReachingEnv) -> np.ndarray:
    return expert_action(env.camera.position, env.camera.euler, env.target_point)


def _approach(
    env: ReachingEnv,
    obs: dict,
    demo: Demonstration,
    backtrack: bool,
    noise: float,
    noise_rng: np.random.Generator | None,
) -> dict:
    """Record labelled frames until the camera is within the arrival tolerance; the camera
    executes each label perturbed by the DART ``noise``."""
    for _ in range(MAX_STEPS):
        if env.distance() <= ARRIVAL_TOLERANCE:
            return obs
        action = _label(env)
        demo.samples.append({**obs, keys.ACTION: action, keys.IS_BACKTRACK: backtrack})
        obs, _ = env.step(perturbed(action, noise, noise_rng))
    raise RuntimeError(f"the expert did not arrive within {MAX_STEPS} steps")


def demonstrate(
    env: ReachingEnv,
    spec: EpisodeSpec,
    rng: np.random.Generator,
    noise: float = 0.0,
    noise_rng: np.random.Generator | None = None,
) -> Demonstration:
    """Run the expert from ``spec`` and record the approach, the arrival and the backtrack.

    ``rng`` draws the backtrack push; ``noise_rng`` the DART noise (a stream of its own, so
    a noiseless demonstration is the same whether or not one is given)."""
    if not 0.0 <= noise <= MAX_NOISE:
        raise ValueError(f"expert noise must be in 0..{MAX_NOISE:g}, got {noise}")
    demo = Demonstration()
    obs = env.reset(spec)
    start = env.camera.position.copy()
    obs = _approach(env, obs, demo, False, noise, noise_rng)
    demo.steps_to_arrival = len(demo.samples)
    demo.samples.append({**obs, keys.ACTION: np.zeros(6), keys.IS_BACKTRACK: False})

    # Push past the target along the start-to-target direction, through the slow-down rule.
    direction = env.target_point - start
    direction /= max(np.linalg.norm(direction), 1e-12)
    push = direction * rng.uniform(*PUSH_RANGE) / SLOWDOWN_DIVISOR
    env.camera.teleport(env.camera.position + push)
    _approach(env, env.observe(), demo, True, noise, noise_rng)
    return demo
