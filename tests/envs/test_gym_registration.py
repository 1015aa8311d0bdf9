"""Gymnasium registration: `gymnasium.make` builds the envs and they pass the env checker."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torchrl_sosf.envs  # noqa: F401  (registers the ids)
from torchrl_sosf.envs.gym_registration import ENV_IDS, GymnasiumWrapper, register_envs

_has = lambda mod: importlib.util.find_spec(mod) is not None  # noqa: E731


@pytest.mark.parametrize("env_id", ["torchrl_sosf/AxesEasy-v0", "torchrl_sosf/AxesHard-v0"])
def test_axes_passes_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_axes_gym_matches_torchrl_dynamics():
    env = gym.make("torchrl_sosf/AxesHard-v0", goals="test", step_size=0.5, goal_radius=2.0)
    obs, info = env.reset(seed=3)
    assert info["goal_id"] >= 4  # test goals are ids 4..7
    goal = obs[2:]
    # "right" moves x by one step; the reward is minus the distance after the move
    obs2, reward, terminated, truncated, _ = env.step(3)
    np.testing.assert_allclose(obs2[:2], obs[:2] + np.array([0.5, 0.0]), atol=1e-6)
    np.testing.assert_allclose(reward, -np.linalg.norm(obs2[:2] - goal), atol=1e-5)
    assert not truncated
    # same seed, same start; episodes end by truncation after max_steps
    obs3, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs3, obs)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(0 if steps % 2 else 1)  # up, down: never arrives
        steps += 1
        done = terminated or truncated
    assert truncated and steps == 25


def test_wrapper_rejects_bad_input():
    from torchrl_sosf.envs import AxesEnv

    with pytest.raises(ValueError, match="batch_size"):
        GymnasiumWrapper(AxesEnv, batch_size=(2,))
    with pytest.raises(ValueError, match="observation_key"):
        GymnasiumWrapper(AxesEnv, observation_key="pixels")
    env = GymnasiumWrapper(AxesEnv)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(4)


def test_make_from_a_fresh_interpreter_with_module_prefix():
    code = (
        "import gymnasium as gym; "
        "e = gym.make('torchrl_sosf.envs:torchrl_sosf/AxesHard-v0'); "
        "print(e.reset(seed=0)[0].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(4,)"


def test_registers_only_installed_extras():
    ids = register_envs()
    assert ids == [i for i in ENV_IDS if i in gym.registry]
    assert ("torchrl_sosf/ReacherHard-v0" in ids) == _has("metaworld")
    assert ("torchrl_sosf/Doom-v0" in ids) == _has("vizdoom")


@pytest.mark.skipif(not _has("metaworld"), reason="extra `reacher` not installed")
def test_reacher_passes_env_checker():
    env = gym.make("torchrl_sosf/ReacherHard-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (6,) and env.action_space.n == 9
    env.close()


@pytest.mark.skipif(not _has("vizdoom"), reason="extra `doom` not installed")
def test_doom_passes_env_checker():
    env = gym.make("torchrl_sosf/Doom-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (120, 160, 3)
    assert env.observation_space.dtype == np.uint8
    env.close()
