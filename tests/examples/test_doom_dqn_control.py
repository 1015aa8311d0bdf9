"""TorchRL's ``MultiStep`` + ``DQNLoss``: the n-step target against its closed form.

``MultiStep`` moves every ``("next", ...)`` entry to the last step of each window except
the done keys, so ``("next", "terminated")`` stays the flag of ``s_{t+1}`` and the stock
TD(0) target bootstraps from a terminal ``s_{t+k}`` for the steps before it. The DQN
control (``benchmarks/doom_dqn_control.py``) moves a copy of the flag with the
observations (``multi_step``) and points the loss at it; the first tests check that
path, the last one pins TorchRL's own behaviour (docs/faq.md, "MultiStep with DQNLoss").
"""

from __future__ import annotations

import importlib.util
import pathlib

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import OneHot
from torchrl.data.postprocs import MultiStep
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss

GAMMA, N_STEPS = 0.9, 3
# one batch row, T = 10: a goal (terminated) at step 4, a truncation at step 7, then the
# batch ends mid-episode at step 9; s_t is state t, the window ends give states 10-12
T, TERMINAL_STEP, TRUNCATED_STEP = 10, 4, 7
NEXT_STATE = [1, 2, 3, 4, 10, 6, 7, 11, 9, 12]  # 10: the goal's terminal frame
NUM_STATES, NUM_ACTIONS = 13, 2
REWARD = [1.0, 1.0, 1.0, 1.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0]
# Q(s, a) = s + 1 + a / 2 (no ties), and a large value on the terminal frame
Q_TABLE = torch.arange(NUM_STATES, dtype=torch.float).unsqueeze(-1) + 1 + torch.tensor([0, 0.5])
Q_TABLE[10] = torch.tensor([40.0, 50.0])
ACTIONS = [t % 2 for t in range(T)]

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")


def _control():
    """``benchmarks/doom_dqn_control.py`` as a module (benchmarks/ is not a package)."""
    path = pathlib.Path(__file__).parents[2] / "benchmarks" / "doom_dqn_control.py"
    spec = importlib.util.spec_from_file_location("doom_dqn_control", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rollout() -> TensorDict:
    """A collector batch ``[1, T]`` with one-hot states (the lookup net reads them)."""
    terminated = torch.zeros(T, 1, dtype=torch.bool)
    terminated[TERMINAL_STEP] = True
    truncated = torch.zeros(T, 1, dtype=torch.bool)
    truncated[TRUNCATED_STEP] = True
    data = TensorDict(
        {
            "observation": nn.functional.one_hot(torch.arange(T), NUM_STATES).float(),
            "action": nn.functional.one_hot(torch.tensor(ACTIONS), NUM_ACTIONS),
            ("next", "observation"): nn.functional.one_hot(
                torch.tensor(NEXT_STATE), NUM_STATES
            ).float(),
            ("next", "reward"): torch.tensor(REWARD).unsqueeze(-1),
            ("next", "terminated"): terminated,
            ("next", "truncated"): truncated,
            ("next", "done"): terminated | truncated,
        },
        [T],
    )
    return data.unsqueeze(0)


def _loss(double_dqn: bool = False) -> DQNLoss:
    """Stock ``DQNLoss`` over a lookup ``Q_TABLE`` (a bias-free linear layer on one-hots)."""
    net = nn.Linear(NUM_STATES, NUM_ACTIONS, bias=False)
    with torch.no_grad():
        net.weight.copy_(Q_TABLE.T)
    actor = QValueActor(net, in_keys=["observation"], spec=OneHot(NUM_ACTIONS))
    loss = DQNLoss(actor, delay_value=True, double_dqn=double_dqn, reduction="none")
    loss.make_value_estimator(gamma=GAMMA)
    return loss


def _n_step_target(t: int, *, through_terminal: bool = False) -> float:
    """``sum_{i<k} gamma^i r_{t+i} + gamma^k max_a Q(s_{t+k}, a)``, the bootstrap only if
    ``s_{t+k}`` is not terminal (``through_terminal``: always, TorchRL's stock target).

    The window ``k <= N_STEPS`` ends at the first done step or at the batch's end.
    """
    total, last = 0.0, t
    for j in range(N_STEPS):
        if t + j >= T:
            break
        last = t + j
        total += GAMMA**j * REWARD[last]
        if last in (TERMINAL_STEP, TRUNCATED_STEP):
            break
    k = last - t + 1
    if last == TERMINAL_STEP and not through_terminal:
        return total
    return total + GAMMA**k * Q_TABLE[NEXT_STATE[last]].max().item()


def _target(loss: DQNLoss, data: TensorDict) -> torch.Tensor:
    """The target ``DQNLoss.forward`` regresses on (its value estimator's estimate)."""
    target = loss.value_estimator.value_estimate(
        data.clone(False), target_params=loss.target_value_network_params
    )
    return target.squeeze(-1).squeeze(0)


@pytest.mark.parametrize("double_dqn", [False, True])
def test_control_n_step_target_stops_at_terminal(double_dqn):
    """The control's path: the target is the closed-form n-step one, and the loss regresses
    ``Q(s_t, a_t)`` on it (online and target nets equal: Double DQN gives the same)."""
    control = _control()
    loss = _loss(double_dqn)
    loss.set_keys(terminated=control.N_STEP_TERMINATED)
    data = control.multi_step(_rollout(), MultiStep(GAMMA, N_STEPS))
    expected = torch.tensor([_n_step_target(t) for t in range(T)])
    # steps 2 and 3 end their window at the goal: no bootstrap from the terminal frame
    assert expected[2].item() == pytest.approx(1 + GAMMA + GAMMA**2 * 10)
    assert expected[3].item() == pytest.approx(1 + GAMMA * 10)
    torch.testing.assert_close(_target(loss, data), expected)
    pred = Q_TABLE[torch.arange(T), torch.tensor(ACTIONS)]
    torch.testing.assert_close(loss(data)["loss"].squeeze(0), (pred - expected) ** 2)


def test_control_multi_step_keeps_one_step_flags():
    """``multi_step`` adds the n-step flag; the one-step flags (read by the episode count and
    ``RareEventSampler``) and the collector's batch are left as they were."""
    control = _control()
    batch = _rollout()
    data = control.multi_step(batch, MultiStep(GAMMA, N_STEPS))
    key = ("next", control.N_STEP_TERMINATED)
    assert key not in batch.keys(include_nested=True)
    torch.testing.assert_close(batch["next", "reward"], torch.tensor([REWARD]).unsqueeze(-1))
    for flag in ("terminated", "done"):
        assert torch.equal(data["next", flag], batch["next", flag])
    # s_{t+k} is the terminal frame for steps 2, 3, 4 (windows of 3, 2, 1 steps)
    assert data[key].squeeze(-1).squeeze(0).nonzero().flatten().tolist() == [2, 3, 4]
    assert data["steps_to_next_obs"].squeeze(0).tolist() == [3, 3, 3, 2, 1, 3, 2, 1, 2, 1]


def test_torchrl_multistep_keeps_one_step_terminated():
    """TorchRL 0.14.1 as it is: after ``MultiStep`` the stock ``DQNLoss`` target of the steps
    whose window ends at a terminal step bootstraps from the terminal observation.

    If this fails, upstream changed ``MultiStep`` (or ``DQNLoss``): revisit the control's
    ``multi_step`` and docs/faq.md.
    """
    data = MultiStep(GAMMA, N_STEPS)(_rollout())
    # the observations move to s_{t+k}, the terminated flag does not
    assert data["next", "observation"].argmax(-1).squeeze(0).tolist()[2:5] == [10, 10, 10]
    assert data["next", "terminated"].squeeze(-1).squeeze(0).nonzero().flatten().tolist() == [4]
    target = _target(_loss(), data)
    stock = torch.tensor([_n_step_target(t, through_terminal=t != TERMINAL_STEP) for t in range(T)])
    torch.testing.assert_close(target, stock)
    correct = torch.tensor([_n_step_target(t) for t in range(T)])
    # the excess is gamma^k max_a Q(terminal frame) on steps 2 and 3 only
    excess = torch.zeros(T)
    excess[2], excess[3] = GAMMA**3 * 50, GAMMA**2 * 50
    torch.testing.assert_close(target - correct, excess)


def test_sf_readout_net_is_the_sf_models_bottleneck():
    """``--net sf_readout``: the ``sf`` conv stack, then Linear layers of 32, 64 and 64 units
    with ReLU (the SF model's phi and psi-head widths in preset=cpu), then Q."""
    from torchrl.modules import MLP

    nets = _control().NETS
    cells, kernels, strides, head, activation = nets["sf_readout"]
    assert (cells, kernels, strides) == nets["sf"][:3]
    mlp = MLP(out_features=4, num_cells=head, activation_class=activation)
    mlp(torch.zeros(1, 10))  # lazy input size
    widths = [m.out_features for m in mlp if isinstance(m, nn.Linear)]
    assert widths == [32, 64, 64, 4]
    assert sum(isinstance(m, nn.ReLU) for m in mlp) == 3
