"""NStepReturns: n-step returns beside the one-step transition, against a plain loop."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_sosf.data import NStepReturns


def trajectories(envs=3, steps=12, seed=0, restart_at=()):
    """A collector-like batch [envs, steps] with episodes that end by termination and by
    truncation; obs of step t in env e is 100 e + t (next: 100 e + t + 1)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(steps, dtype=torch.float32)
    obs = (100 * torch.arange(envs, dtype=torch.float32)[:, None] + t).unsqueeze(-1)
    terminated = torch.rand(envs, steps, 1, generator=g) < 0.15
    truncated = (torch.rand(envs, steps, 1, generator=g) < 0.1) & ~terminated
    restart = torch.zeros(envs, steps, 1, dtype=torch.bool)
    for e, s in restart_at:
        restart[e, s] = True
    return TensorDict(
        {
            "observation": obs.expand(envs, steps, 2).clone(),  # 2 columns: shape kept
            ("next", "observation"): (obs + 1).expand(envs, steps, 2).clone(),
            ("next", "reward"): torch.randn(envs, steps, 1, generator=g),
            ("next", "terminated"): terminated,
            ("next", "truncated"): truncated,
            ("next", "done"): terminated | truncated,
            ("next", "env_restarted"): restart,
        },
        [envs, steps],
    )


def reference(data, n, gamma):
    """The n-step entries by a loop over each window."""
    envs, steps = data.shape
    out = {"reward": torch.zeros(envs, steps), "steps": torch.zeros(envs, steps, dtype=torch.long)}
    out["terminated"] = torch.zeros(envs, steps, dtype=torch.bool)
    out["observation"] = torch.zeros(envs, steps, 2)
    for e in range(envs):
        for t in range(steps):
            total, last = 0.0, t
            for j in range(n):
                s = t + j
                if s >= steps or (j > 0 and data["next", "env_restarted"][e, s]):
                    break
                total += gamma**j * float(data["next", "reward"][e, s])
                last = s
                if data["next", "done"][e, s]:
                    break
            out["reward"][e, t] = total
            out["steps"][e, t] = last - t + 1
            out["terminated"][e, t] = data["next", "terminated"][e, last]
            out["observation"][e, t] = data["next", "observation"][e, last]
    return out


@pytest.mark.parametrize("n", [1, 2, 5, 20])
def test_matches_a_loop_over_each_window(n):
    data = trajectories(restart_at=[(0, 4), (2, 9)])
    assert data["next", "terminated"].any() and data["next", "truncated"].any()
    expected = reference(data, n, gamma=0.9)
    out = NStepReturns(n, 0.9)(data.clone())
    torch.testing.assert_close(out["n_step", "reward"].squeeze(-1), expected["reward"])
    assert torch.equal(out["n_step", "steps"].squeeze(-1), expected["steps"])
    assert torch.equal(out["n_step", "terminated"].squeeze(-1), expected["terminated"])
    assert torch.equal(out["n_step", "observation"], expected["observation"])
    # the one-step entries are left as they were
    for key in (("next", "observation"), ("next", "reward"), ("next", "done")):
        assert torch.equal(out[key], data[key])
    if n == 1:  # one step: the n-step entries are the one-step ones
        assert torch.equal(out["n_step", "observation"], data["next", "observation"])
        torch.testing.assert_close(out["n_step", "reward"], data["next", "reward"])


def test_windows_stop_at_an_episode_end_a_restart_and_the_batch_end():
    data = trajectories(envs=1, steps=8, restart_at=[(0, 5)])
    data["next", "terminated"].zero_()
    data["next", "truncated"].zero_()
    data["next", "terminated"][0, 1] = True
    data["next", "done"] = data["next", "terminated"] | data["next", "truncated"]
    out = NStepReturns(4, 0.5)(data)
    # step 1 terminates; step 5 is a restart (step 4's window ends before it); 8 steps
    assert out["n_step", "steps"].flatten().tolist() == [2, 1, 3, 2, 1, 3, 2, 1]
    assert out["n_step", "terminated"].flatten().tolist() == [True, True] + [False] * 6
    # s_{t+k}: step 2's window ends at step 4, whose next observation is 5
    assert out["n_step", "observation"][0, 2, 0].item() == 5.0


def test_more_leading_dims_and_other_keys():
    data = trajectories(envs=4, steps=6).reshape(2, 2, 6)
    data.rename_key_(("next", "observation"), ("next", "pixels"))
    data.rename_key_("observation", "pixels")
    out = NStepReturns(3, 0.99, observation_keys=["pixels"], out_key=("multi", "step"))(data)
    assert out["multi", "step", "pixels"].shape == (2, 2, 6, 2)
    expected = reference(trajectories(envs=4, steps=6), 3, 0.99)  # the same batch, [envs, time]
    assert torch.equal(out["multi", "step", "steps"].reshape(4, 6), expected["steps"])


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="n_steps must be a positive int, got 0"):
        NStepReturns(0, 0.9)
    with pytest.raises(ValueError, match="n_steps must be a positive int, got 2.5"):
        NStepReturns(2.5, 0.9)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\], got 1.5"):
        NStepReturns(3, 1.5)
    with pytest.raises(ValueError, match="observation_keys must name"):
        NStepReturns(3, 0.9, observation_keys=[])
    with pytest.raises(ValueError, match="time dimension"):
        NStepReturns(3, 0.9)(TensorDict({}, []))
