"""The RL cropping agent: its environment and training with stable-baselines3."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from lit_attention import keys
from lit_attention.cli import main
from lit_attention.data.splits import split_demos
from lit_attention.rl.crop_env import CropEnv
from tests.tiny import logged_events


def _splits():
    train, val, _ = split_demos(10, 0.8)  # the tiny dataset's 10 demonstrations
    return train, val


def _features(images: np.ndarray) -> np.ndarray:
    return images.reshape(len(images), -1)[:, :6].astype(np.float32) / 255  # cheap, fixed


@pytest.mark.parametrize("features", [None, _features], ids=["image", "features"])
def test_the_environment_passes_both_checkers(tiny_dataset, features):
    env = CropEnv(tiny_dataset, _splits(), features=features, inner_epochs=1)
    gymnasium_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


def test_a_walk_keeps_the_window_inside_and_ends_with_the_validation_loss(tiny_dataset):
    env = CropEnv(tiny_dataset, _splits(), features=_features, inner_epochs=1)
    env.reset(seed=0)
    frames = len(env.frames["train"]["starts"])
    for step in range(frames):
        observation, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0]))
        assert not truncated and terminated == (step == frames - 1)
        if not terminated:
            assert reward == 0.0
    limit = 1 - np.array([32 / 128, 24 / 96])
    assert np.all(np.abs(np.stack(env._centres)) <= limit + 1e-6)  # pushed to a corner, inside
    assert reward == -info["val_loss"] < 0 and info["pixel_distance"] > 0
    env.predict = lambda observation: np.zeros(2, np.float32)  # an agent that never moves
    assert env.pixel_distance("val", env.walk("val")) == info["val_pixel_distance"]


def _rl_crop_args(algo: str, data, dsae, out, timesteps: int, every: int) -> list[str]:
    """A few hundred steps of rl-crop on the tiny dataset's DSAE keypoints."""
    buffer = ["--buffer-size", "1000"] if algo == "sac" else []  # PPO has no replay buffer
    return ["rl-crop", "--algo", algo, "--data", str(data), "--out", str(out),
            "--dsae-checkpoint", str(dsae), "--timesteps", str(timesteps), "--every", str(every),
            "--inner-epochs", "1", *buffer]  # fmt: skip


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_crop_trains_and_saves_an_agent(tiny_dataset, tiny_dsae, tmp_path, algo, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # everything goes to --out
    out = tmp_path / algo
    assert main(_rl_crop_args(algo, tiny_dataset, tiny_dsae, out, timesteps=160, every=80)) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["algo"] == algo and [step for step, _ in result["history"]][:2] == [80, 160]
    assert (out / "agent.zip").is_file()
    (events_file,) = (out / "tensorboard").rglob("events.*")
    distances = [e.step for e in logged_events(events_file).Scalars("rl/val_pixel_distance")]
    assert distances[:2] == [80, 160]  # in TensorBoard at its step, SAC's too
    assert list(cwd.iterdir()) == []


@pytest.mark.parametrize(("algo", "steps"), [("ppo", [64, 128, 192, 256]), ("sac", [64, 128, 130])])
def test_rl_crop_prints_each_distance_and_ends_its_history_with_the_saved_agent(
    tiny_dataset, tiny_dsae, tmp_path, capsys, algo, steps
):
    from stable_baselines3 import PPO, SAC

    from lit_attention.data.splits import rl_splits
    from lit_attention.rl.agent import dsae_features

    out = tmp_path / algo
    assert main(_rl_crop_args(algo, tiny_dataset, tiny_dsae, out, timesteps=130, every=64)) == 0
    result = json.loads((out / "result.json").read_text())
    assert [step for step, _ in result["history"]] == steps  # PPO ends its 128-step rollout
    assert result["timesteps"] == steps[-1] and result["requested_timesteps"] == 130
    assert result["val_pixel_distance"] == result["history"][-1][1]
    output = capsys.readouterr().out
    rounded = "rl-crop: ppo trains in whole rollouts of 128 steps, so 130 timesteps become 256"
    assert (rounded in output) == (algo == "ppo")
    printed = [line for line in output.splitlines() if "rl-crop step" in line]
    assert printed == [
        f"rl-crop step {step}/{steps[-1]}: validation crop-to-target distance {distance:.1f} px"
        for step, distance in result["history"]
    ]
    agent = {"ppo": PPO, "sac": SAC}[algo].load(out / "agent.zip")  # the saved agent's distance
    splits = rl_splits(10)  # rl-crop's 60/30 split of the tiny dataset's 10 demonstrations
    env = CropEnv(tiny_dataset, splits, features=dsae_features(tiny_dsae), inner_epochs=1)
    env.predict = lambda observation: agent.predict(observation, deterministic=True)[0]
    saved = env.pixel_distance("val", env.walk("val"))
    assert saved == pytest.approx(result["val_pixel_distance"], abs=1e-6)


def test_bad_rl_crop_arguments_are_one_line_errors(tiny_dataset, tmp_path, capsys):
    args = ["rl-crop", "--algo", "ppo", "--data", str(tiny_dataset), "--out", str(tmp_path)]
    assert main(args) == 2  # keypoints without a DSAE
    assert "--observation keypoints needs --dsae-checkpoint" in capsys.readouterr().err
    assert main([*args, "--observation", "pixels"]) == 2
    assert "unknown observation 'pixels'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="inner_epochs must be at least 1"):
        CropEnv(tiny_dataset, _splits(), inner_epochs=0)
    assert main([*args, "--observation", "image", "--dsae-checkpoint", "x.ckpt"]) == 2
    assert "--observation image takes no --dsae-checkpoint" in capsys.readouterr().err


def test_a_replay_buffer_larger_than_memory_is_refused_before_anything_is_written(
    tiny_dataset, tmp_path, capsys, monkeypatch
):
    import lit_attention.rl.agent as agent

    pages = {"SC_PAGE_SIZE": 4096, "SC_PHYS_PAGES": 2**18}  # a machine of 1 GiB
    monkeypatch.setattr(agent.os, "sysconf", pages.__getitem__)
    out = tmp_path / "sac"
    args = ["rl-crop", "--algo", "sac", "--observation", "image", "--data", str(tiny_dataset),
            "--out", str(out), "--timesteps", "8"]  # fmt: skip
    assert main(args) == 2  # the default 1e6 transitions of the image: 68.7 GiB
    error = capsys.readouterr().err.strip()
    assert error == (
        "error: SAC's replay buffer of 1000000 transitions of the image needs 68.7 GiB, more "
        "than this machine's 1.0 GiB; pass --buffer-size 7280 or fewer"
    )
    assert not out.exists()


def test_rl_crop_refuses_an_out_that_holds_an_agent(tiny_dataset, tiny_agent, capsys):
    before = tiny_agent.read_bytes()
    args = ["rl-crop", "--algo", "ppo", "--observation", "image", "--data", str(tiny_dataset),
            "--out", str(tiny_agent.parent)]  # fmt: skip
    assert main(args) == 2
    assert "already holds an agent (agent.zip); pass another --out" in capsys.readouterr().err
    assert tiny_agent.read_bytes() == before


def _agent_policy(tiny_agent, tiny_dsae):
    from lit_attention.models.agent_crop import AgentCropPolicy

    return AgentCropPolicy(str(tiny_agent), "ppo", str(tiny_dsae)).eval()


def test_the_crop_controller_trains_on_the_crops_of_the_agents_walk(
    tiny_dataset, tiny_agent, tiny_dsae
):
    from lit_attention.data.cache import open_dataset
    from lit_attention.nn.stn import pixels_to_grid
    from lit_attention.rl.agent import dsae_features

    policy = _agent_policy(tiny_agent, tiny_dsae)
    env = CropEnv(tiny_dataset, _splits(), features=dsae_features(tiny_dsae), inner_epochs=1)
    env.predict = policy._predict
    dataset = open_dataset(tiny_dataset)
    images = np.asarray(dataset.arrays[keys.IMAGE])
    slices = [dataset.demo_slices()[d] for d in _splits()[0]]
    centres = np.concatenate(
        [policy.window_centres(images[s], np.full((len(images[s]), 2), np.nan)) for s in slices]
    )  # the target pixels are never read
    size = np.array(images.shape[2:0:-1])
    np.testing.assert_allclose(pixels_to_grid(centres, size), env.walk("train"), atol=1e-5)


def test_the_crop_controller_steps_its_window_like_the_walk_in_closed_loop(
    tiny_dataset, tiny_agent, tiny_dsae
):
    from lit_attention.data.cache import open_dataset
    from lit_attention.eval.visualise import annotate_frames, policy_frames

    policy = _agent_policy(tiny_agent, tiny_dsae)
    dataset = open_dataset(tiny_dataset)
    demo = dataset.demo_slices()[0]
    observations = [
        {key: dataset.arrays[key][i] for key in (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE)}
        for i in range(demo.start, demo.stop)
    ]
    walked = policy.window_centres(np.stack([o[keys.IMAGE] for o in observations]), None)
    for _ in range(2):  # reset() starts the window again from the image centre
        policy.reset()
        for observation in observations:
            policy.act(observation)
        assert len(policy.window_history) == len(observations)
    boxes = np.stack(policy.window_history)
    np.testing.assert_allclose((boxes[:, :2] + boxes[:, 2:]) / 2, walked, atol=0.51)
    assert np.array_equal(policy.window(observations[-1]), policy.window_history[-1])
    drawn, plain = policy_frames(policy, observations), annotate_frames(observations)
    assert all(not np.array_equal(a, b) for a, b in zip(drawn, plain, strict=True))


def test_an_agent_on_other_observations_is_refused(tiny_agent):
    from lit_attention.models.agent_crop import AgentCropPolicy

    with pytest.raises(ValueError, match="does not observe the image"):
        AgentCropPolicy(str(tiny_agent), "ppo")  # a keypoint agent without its DSAE
    with pytest.raises(ValueError, match="unknown agent algorithm 'dqn'"):
        AgentCropPolicy(str(tiny_agent), "dqn")


def test_a_crop_controller_on_an_image_agent_walks_and_rebuilds_from_its_checkpoint(
    tiny_dataset, tiny_image_agent
):
    """stable-baselines3 trains an image agent on channels-first images; the controller must
    accept that agent and rebuild the same network from its recorded architecture."""
    from lit_attention.data.cache import open_dataset
    from lit_attention.models.agent_crop import AgentCropPolicy

    policy = AgentCropPolicy(str(tiny_image_agent), "ppo").eval()
    assert policy.hparams["agent_network"] == {"algo": "ppo", "feature_width": None}
    rebuilt = AgentCropPolicy(None, "ppo", agent_network=policy.hparams["agent_network"])
    rebuilt.load_state_dict(policy.state_dict())
    images = np.asarray(open_dataset(tiny_dataset).arrays[keys.IMAGE][:6])
    walked = policy.window_centres(images, None)
    np.testing.assert_array_equal(rebuilt.eval().window_centres(images, None), walked)
    assert walked.shape == (6, 2) and np.all(np.isfinite(walked))


def test_an_agent_of_another_algorithm_or_a_ppo_buffer_is_refused(tiny_dataset, tiny_agent):
    from lit_attention.models.agent_crop import AgentCropPolicy
    from lit_attention.rl.agent import train_crop_agent

    with pytest.raises(ValueError, match="is not a sac agent"):
        AgentCropPolicy(str(tiny_agent), "sac")  # tiny_agent is PPO's
    with pytest.raises(ValueError, match="buffer_size 1000 is not allowed with ppo"):
        train_crop_agent(tiny_dataset, _splits(), "ppo", 128, "unused", buffer_size=1000)


def test_the_agent_trains_on_60_percent_and_validates_on_the_next_30():
    from lit_attention.data.splits import rl_splits

    assert rl_splits(150) == (range(0, 90), range(90, 135))  # thesis section 8.2; 10% unused
    assert rl_splits(10) == (range(0, 6), range(6, 9))
    with pytest.raises(ValueError, match="too small to split 60/30/10"):
        rl_splits(2)
