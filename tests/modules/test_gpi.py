"""Multi-task SecondOrderReward, multi-policy SFValueOperator and GPIPolicy: shapes, keys, errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.modules import (
    GPIPolicy,
    LambdaNoiseExploration,
    SecondOrderReward,
    SFValueOperator,
    VarianceBonusExploration,
    make_sf_mlp,
    packed_size,
    packed_trace,
)
from torchrl_sosf.objectives import SecondOrderSFLoss, SFRewardLoss

Z, A, OBS, P = 3, 4, 5, 2


def _op(num_policies=P, num_tasks=None, flat=True, beta=1.0, seed=0):
    torch.manual_seed(seed)
    n = packed_size(Z)
    shape_psi = (num_policies, A, Z)
    shape_lam = (num_policies, A, n)

    class Shaped(nn.Module):  # a head returning [..., P, A, w] instead of flat
        def __init__(self, out):
            super().__init__()
            self.lin, self.out = nn.Linear(Z, int(torch.tensor(out).prod())), out

        def forward(self, phi):
            return self.lin(phi).unflatten(-1, self.out)

    psi_head = nn.Linear(Z, num_policies * A * Z) if flat else Shaped(shape_psi)
    lam_head = nn.Linear(Z, num_policies * A * n) if flat else Shaped(shape_lam)
    return SFValueOperator(
        nn.Linear(OBS, Z),
        psi_head,
        lam_head if beta else None,
        SecondOrderReward(Z, num_tasks=num_tasks or num_policies),
        A,
        beta=beta,
        num_policies=num_policies,
    )


def _td(n=6, task=None, num=P):
    task = torch.arange(n) % num if task is None else task
    return TensorDict({"observation": torch.randn(n, OBS), "task_id": task}, [n])


# -- SecondOrderReward(num_tasks=T) ------------------------------------------------------
def test_multitask_reward_rows_match_single_task_rewards():
    rewards = SecondOrderReward(Z, rank=2, num_tasks=3)
    assert rewards.o.shape == (3, Z) and rewards.L.shape == (3, Z, 2) == rewards.R.shape
    phi = torch.randn(7, Z)
    task = torch.tensor([0, 1, 2, 2, 1, 0, 1])
    for t in range(3):  # each row is a single-task reward with that row's parameters
        single = SecondOrderReward(Z, rank=2)
        with torch.no_grad():
            single.o.copy_(rewards.o[t]), single.L.copy_(rewards.L[t]), single.R.copy_(rewards.R[t])
        for beta in (0.0, 1.0):
            sel = task == t
            torch.testing.assert_close(rewards(phi, beta, task=task)[sel], single(phi, beta)[sel])
            torch.testing.assert_close(rewards(phi, beta)[:, t], single(phi, beta))
            psi, lam = torch.randn(7, A, Z), torch.randn(7, A, packed_size(Z))
            torch.testing.assert_close(
                rewards.value(psi, lam, beta, task=task)[sel], single.value(psi, lam, beta)[sel]
            )
    # a trailing 1 on task is accepted
    torch.testing.assert_close(rewards(phi, task=task[:, None]), rewards(phi, task=task))
    torch.testing.assert_close(rewards.matrix()[1], rewards.L[1] @ rewards.R[1].T)  # [T, z, z]


def test_add_tasks_constant_plus_noise_keeps_old_rows():
    rewards = SecondOrderReward(Z, num_tasks=2)
    old = rewards.o.detach().clone()
    torch.manual_seed(0)
    ids = rewards.add_tasks(3, init_value=0.1, init_noise=0.01)
    assert ids.tolist() == [2, 3, 4] and rewards.num_tasks == 5
    assert rewards.o.shape == (5, Z) and rewards.L.shape == (5, Z, Z)
    torch.testing.assert_close(rewards.o[:2], old)
    new = rewards.L[2:]
    assert (new - 0.1).abs().max() < 0.06 and (new - 0.1).abs().max() > 0  # noise around 0.1
    assert not torch.equal(rewards.L[2:], rewards.R[2:])  # the noise breaks the symmetry
    assert "num_tasks=5" in repr(rewards)


def test_single_task_reward_is_unchanged():
    torch.manual_seed(0)
    reward = SecondOrderReward(Z)
    assert reward.o.shape == (Z,) and reward.num_tasks is None
    phi = torch.randn(4, Z)
    expected = phi @ reward.o + (phi @ reward.matrix() * phi).sum(-1)
    torch.testing.assert_close(reward(phi), expected)
    with pytest.raises(ValueError, match="num_tasks=None"):
        reward(phi, task=torch.zeros(4, dtype=torch.long))
    with pytest.raises(ValueError, match="add_tasks needs a multi-task reward"):
        reward.add_tasks(1)


@pytest.mark.parametrize(
    "task, match",
    [
        (
            torch.tensor([0.0, 1.0, 0.0, 1.0]),
            r"task must be an integer \(int64\) tensor .*\[0, 2\)",
        ),
        (torch.tensor([0, 1, 2, 0]), r"task ids in \[0, 2\) .*got ids in \[0, 2\]"),
        (torch.tensor([-1, 0, 0, 0]), r"task ids in \[0, 2\)"),
        (torch.tensor([0, 1]), r"task must have the batch shape \(4,\)"),
    ],
)
def test_reward_bad_task(task, match):
    with pytest.raises(ValueError, match=match):
        SecondOrderReward(Z, num_tasks=2)(torch.randn(4, Z), task=task)


def test_reward_bad_num_tasks():
    with pytest.raises(ValueError, match="num_tasks must be a positive int, got 0"):
        SecondOrderReward(Z, num_tasks=0)
    with pytest.raises(ValueError, match="task is required"):
        SecondOrderReward(Z, num_tasks=2).value(torch.randn(3, A, Z), None, 0.0)


# -- SFValueOperator(num_policies=P) ----------------------------------------------------------
@pytest.mark.parametrize("flat", [True, False])
def test_operator_shapes_and_values(flat):
    op = _op(flat=flat)
    td = op(_td())
    n = packed_size(Z)
    assert td["psi"].shape == (6, P, A, Z) and td["lambda"].shape == (6, P, A, n)
    assert td["action_value"].shape == (6, A) and td["chosen_action_value"].shape == (6, 1)
    assert td["action"].shape == (6, A) and (td["action"].sum(-1) == 1).all()
    # Q of policy k = task under reward row k, by hand
    for i, k in enumerate(td["task_id"].tolist()):
        psi, lam = td["psi"][i, k], td["lambda"][i, k]
        q = psi @ op.reward.o[k] + packed_trace(op.reward.matrix()[k], lam)
        torch.testing.assert_close(td["action_value"][i], q)
    assert op.in_keys == ["observation", "task_id"]


def test_operator_heads_run_once_for_all_policies():
    op = _op()
    calls = []
    op.psi_head.register_forward_hook(lambda *args: calls.append(1))
    op(_td(n=8))
    assert len(calls) == 1


def test_operator_linear_beta0():
    op = _op(beta=0.0)
    td = op(_td())
    assert "lambda" not in td.keys()
    psi = td["psi"][torch.arange(6), td["task_id"]]
    torch.testing.assert_close(
        td["action_value"], (psi * op.reward.o[td["task_id"]][:, None]).sum(-1)
    )


def test_operator_set_keys_and_task_key():
    op = _op()
    op.set_keys(task_id="goal", action_value="q")
    assert "goal" in op.in_keys and "q" in op.out_keys
    td = _td().rename_key_("task_id", "goal")
    assert op(td)["q"].shape == (6, A)
    op2 = SFValueOperator(
        nn.Linear(OBS, Z),
        nn.Linear(Z, P * A * Z),
        None,
        SecondOrderReward(Z, num_tasks=P),
        A,
        beta=0.0,
        num_policies=P,
        task_key=("agent", "task"),
    )
    td = TensorDict(
        {"observation": torch.randn(3, OBS), ("agent", "task"): torch.ones(3).long()}, [3]
    )
    assert op2(td)["action_value"].shape == (3, A)


def test_operator_bad_input():
    reward = SecondOrderReward(Z, num_tasks=2)
    args = (nn.Linear(OBS, Z), nn.Linear(Z, 2 * A * Z), None, reward, A)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="num_policies must be a positive int"):
            SFValueOperator(*args, beta=0.0, num_policies=bad)
    with pytest.raises(ValueError, match=r"num_tasks >= num_policies \(3\)"):
        SFValueOperator(*args, beta=0.0, num_policies=3)
    with pytest.raises(ValueError, match="needs num_policies"):
        SFValueOperator(*args, beta=0.0)
    op = _op()
    with pytest.raises(ValueError, match="no 'task_id' entry"):
        op(TensorDict({"observation": torch.randn(3, OBS)}, [3]))
    with pytest.raises(ValueError, match=r"task_id must hold task ids in \[0, 2\) \(2 policies\)"):
        op(_td(task=torch.tensor([0, 1, 2, 0, 0, 0])))
    with pytest.raises(ValueError, match=r"task_id must be an integer \(int64\) tensor"):
        op(_td(task=torch.zeros(6)))
    with pytest.raises(ValueError, match=r"psi_head must output \[\.\.\., 2 \* 4 \* 3\]"):
        SFValueOperator(
            nn.Linear(OBS, Z), nn.Linear(Z, A * Z), None, reward, A, beta=0.0, num_policies=2
        )(_td())


# -- GPIPolicy ----------------------------------------------------------------------------
def test_gpi_is_max_over_policies_of_the_task_row():
    op = _op(num_tasks=3)  # rows 0, 1: the training tasks; row 2: a new task
    gpi = GPIPolicy(op)
    task = torch.tensor([2, 2, 0, 1, 2, 0])
    td = gpi(_td(task=task))
    q = torch.stack(
        [
            torch.stack([td["psi"][i, p] @ op.reward.o[t] for p in range(P)])
            + torch.stack(
                [packed_trace(op.reward.matrix()[t], td["lambda"][i, p]) for p in range(P)]
            )
            for i, t in enumerate(task.tolist())
        ]
    )  # [6, P, A]
    torch.testing.assert_close(td["action_value"], q.max(1).values)
    assert td["gpi_index"].dtype == torch.int64 and td["gpi_index"].shape == (6, A)
    assert torch.equal(td["gpi_index"], q.argmax(1))
    best = td["action_value"].argmax(-1)
    assert torch.equal(td["action"].argmax(-1), best)
    torch.testing.assert_close(
        td["chosen_action_value"].squeeze(-1), td["action_value"].max(-1).values
    )
    assert gpi.in_keys == ["observation", "task_id"]
    assert gpi.out_keys[-4:] == ["action_value", "gpi_index", "action", "chosen_action_value"]


def test_gpi_own_task_upper_bounds_the_operator():
    op = _op()
    td = op(_td())
    gpi_td = GPIPolicy(op)(_td().update({"observation": td["observation"]}))
    assert (gpi_td["action_value"] >= td["action_value"] - 1e-6).all()


def test_gpi_policy_of_task_ablation_and_separate_reward():
    op = _op()
    other = SecondOrderReward(Z, num_tasks=4)
    gpi = GPIPolicy(op, reward=other, policy_of_task=[0, 1, 0, 1])
    td = gpi(_td(task=torch.tensor([0, 1, 2, 3, 3, 2]), num=4))
    q = other.value(td["psi"], td["lambda"], 1.0, task=td["task_id"])  # [6, P, A]
    expected = q[torch.arange(6), torch.tensor([0, 1, 0, 1, 1, 0])]
    torch.testing.assert_close(td["action_value"], expected)
    assert (td["gpi_index"] == torch.tensor([0, 1, 0, 1, 1, 0])[:, None]).all()
    assert "_reward.o" in dict(gpi.named_parameters())


def test_gpi_set_keys_and_bad_input():
    op = _op()
    gpi = GPIPolicy(op, task_key="goal")
    gpi.set_keys(gpi_index="which", action_value="q")
    td = gpi(_td().rename_key_("task_id", "goal"))
    assert td["which"].shape == (6, A) and td["q"].shape == (6, A)
    # the spec follows the renamed keys; the action's encoding is the operator's
    assert set(gpi.spec.keys()) == {"action", "q", "chosen_action_value"}
    assert gpi.action_spec is gpi.spec["action"] and gpi.action_spec == op.action_spec
    assert gpi.spec["q"].shape == (A,) and "q" not in op.spec.keys()
    with pytest.raises(ValueError, match="needs an operator with several policies"):
        GPIPolicy(make_sf_mlp(OBS, A, feature_dim=Z))
    with pytest.raises(ValueError, match=r"goal must hold task ids in \[0, 2\) \(2 reward rows"):
        gpi(_td(task=torch.tensor([0, 1, 5, 0, 0, 0])).rename_key_("task_id", "goal"))
    with pytest.raises(ValueError, match="no 'goal' entry"):
        gpi(TensorDict({"observation": torch.randn(2, OBS)}, [2]))
    with pytest.raises(ValueError, match=r"goal must be an integer \(int64\)"):
        gpi(_td(task=torch.zeros(6)).rename_key_("task_id", "goal"))
    with pytest.raises(ValueError, match=r"policy_of_task must hold task ids in \[0, 2\)"):
        GPIPolicy(op, policy_of_task=[0, 2])
    with pytest.raises(ValueError, match="single-policy operators only"):
        VarianceBonusExploration(GPIPolicy(op), gamma=0.9)


def test_lambda_noise_follows_gpi_and_alpha_zero_is_greedy():
    op = _op(num_tasks=3)
    gpi = GPIPolicy(op)
    explore = LambdaNoiseExploration(gpi, alpha_init=0.0, alpha_end=0.0)
    assert "task_id" in explore.in_keys
    td = _td(task=torch.tensor([2, 0, 1, 2, 2, 1]))
    greedy = gpi(td.clone())
    out = TensorDictSequential(gpi, explore)(td.clone())
    torch.testing.assert_close(out["action_value"], greedy["action_value"])
    explore = LambdaNoiseExploration(gpi, alpha_init=5.0, alpha_end=5.0)
    torch.manual_seed(0)
    noisy = TensorDictSequential(gpi, explore)(td.clone())
    assert not torch.allclose(noisy["action_value"], greedy["action_value"])
    # a multi-policy operator without GPI works too: the policy of each sample's task
    td = _td()
    out = TensorDictSequential(op, LambdaNoiseExploration(op, alpha_init=0.0, alpha_end=0.0))(td)
    torch.testing.assert_close(
        out["action_value"], op(_td().update({"observation": td["observation"]}))["action_value"]
    )


def _axes_with_task(n=4, goals="train"):
    # AxesEnv writes task_id (= goal_id) at the root and under "next"
    return AxesEnv(batch_size=(n,), variant="hard", goals=goals, seed=0)


@pytest.mark.parametrize("explore", ["egreedy", "lambda"])
def test_collector_rollout_with_gpi(explore):
    env = _axes_with_task(goals="test")
    op = make_sf_mlp(4, 4, feature_dim=Z, num_policies=4)
    op.reward.add_tasks(4)  # rows 4..7: the test goals
    gpi = GPIPolicy(op)
    module = (
        EGreedyModule(gpi.action_spec, eps_init=0.5, eps_end=0.1, annealing_num_steps=100)
        if explore == "egreedy"
        else LambdaNoiseExploration(gpi, alpha_init=1.0, annealing_num_steps=100)
    )
    policy = TensorDictSequential(gpi, module)
    collector = Collector(
        env, policy, frames_per_batch=32, total_frames=64, auto_register_policy_transforms=False
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    batch = batches[0]
    assert batch.shape == (4, 8)
    assert batch["gpi_index"].shape == (4, 8, 4) and batch["gpi_index"].dtype == torch.int64
    assert ((batch["gpi_index"] >= 0) & (batch["gpi_index"] < 4)).all()
    assert (batch["task_id"] >= 4).all() and (batch["action"].sum(-1) == 1).all()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy(env.reset())
    assert torch.equal(td["action"].argmax(-1), td["action_value"].argmax(-1))


def test_multitask_losses_train_the_task_row_and_policy():
    op = make_sf_mlp(4, 4, feature_dim=Z, num_policies=4)
    env = _axes_with_task()
    data = env.rollout(6, op, break_when_any_done=False).reshape(-1)
    loss = SecondOrderSFLoss(op, gamma=0.9)
    assert "task_id" in loss.in_keys
    out = loss(data)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    # only the rows of the tasks in the batch get a reward gradient
    used = data["task_id"].unique()
    unused = [t for t in range(4) if t not in used.tolist()]
    assert (op.reward.o.grad[used].abs().sum(-1) > 0).all()
    assert all(op.reward.o.grad[t].abs().sum() == 0 for t in unused)
    # the task id may be read under "next" only
    moved = data.clone()
    moved.set(("next", "task_id"), moved.pop("task_id"))
    torch.testing.assert_close(loss(moved)["loss_psi"], out["loss_psi"])
    with pytest.raises(ValueError, match=r"no 'task_id' entry \(nor \('next', 'task_id'\)\)"):
        loss(data.exclude("task_id", ("next", "task_id")))
    with pytest.raises(ValueError, match=r"task_id must be an integer \(int64\)"):
        loss(data.set("task_id", data["task_id"].float()))
    with pytest.raises(ValueError, match="terminal must be one of"):
        SecondOrderSFLoss(op, terminal="never")


def test_reward_loss_new_rows_and_range():
    op = make_sf_mlp(4, 4, feature_dim=Z, num_policies=4)
    trained = op.reward.o.detach().clone()
    loss = SFRewardLoss(op, num_new_tasks=4, init_value=0.1)
    assert op.reward.num_tasks == 8
    torch.testing.assert_close(op.reward.o[:4], trained)  # the trained rows are kept
    assert (op.reward.o[4:] == 0.1).all()
    env = _axes_with_task(goals="test")
    data = env.rollout(5, GPIPolicy(op), break_when_any_done=False).reshape(-1)
    loss(data)["loss_reward"].backward()
    assert op.reward.o.grad[:4].abs().sum() == 0 and op.reward.o.grad[4:].abs().sum() > 0
    short = make_sf_mlp(4, 4, feature_dim=Z, num_policies=4)
    short_loss = SFRewardLoss(short)  # 4 rows: the test goals' ids 4..7 are not covered
    with pytest.raises(ValueError, match=r"task_id must hold task ids in \[0, 4\) \(4 reward rows"):
        short_loss(data)
