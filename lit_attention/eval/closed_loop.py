"""One closed-loop episode: a policy acting in an environment from an episode's start, and
what came of it (the distances, the verdict and, when asked, where the policy looked)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from lit_attention.eval.grounding import episode_grounding
from lit_attention.eval.metrics import EpisodeResult, episode_result
from lit_attention.policy import Gaze, Policy, ShowsGaze
from lit_attention.sim.env import ReachingEnv
from lit_attention.sim.scenes import EpisodeSpec


def run_episode(
    env: ReachingEnv,
    policy: Policy,
    spec: EpisodeSpec,
    steps: int,
    on_frame: Callable[[dict], None] | None = None,
    grounding: bool = False,
) -> EpisodeResult:
    """Run ``steps`` actions of ``policy`` from ``spec``; ``on_frame`` sees every observation.
    Success is the environment's verdict after the last step. With ``grounding`` (an
    environment that renders the target's mask) the result also says where the policy looked
    (:func:`~lit_attention.eval.grounding.episode_grounding`)."""
    seen: list[dict] = []
    obs = env.reset(spec)
    policy.reset()
    distances, info = [env.distance()], {"success": False}
    for _ in range(steps):
        if on_frame is not None:
            on_frame(obs)
        if grounding:
            seen.append(obs)
        obs, info = env.step(policy.act(obs))
        distances.append(info["distance"])
    if on_frame is not None:
        on_frame(obs)
    result = episode_result(
        distances, info["success"], start_yaw=spec.start_offset[5], failure=info.get("failure")
    )
    if not grounding:
        return result
    # the gazes of the whole episode (a history-keeping policy aligns them so), then those of
    # the observations it acted on: the last one, after the final action, has no gaze
    gazes = _gazes(policy, [*seen, obs])[: len(seen)]
    return replace(result, grounding=episode_grounding(gazes, seen))


def _gazes(policy: Policy, observations: list[dict]) -> list[Gaze | None]:
    """Where ``policy`` looked at each observation, as far as it can say."""
    if hasattr(policy, "grounding_gazes"):
        return policy.grounding_gazes(observations)
    if isinstance(policy, ShowsGaze):
        return policy.gazes(observations)
    return [None] * len(observations)
