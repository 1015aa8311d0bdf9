"""``SFRewardLoss``: the reward-only loss of transfer (Section 4.4, Appendix E)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from torchrl_sosf._compat import priority_weight, reduce_loss
from torchrl_sosf._validation import check_int
from torchrl_sosf.modules.reward import SecondOrderReward, task_index
from torchrl_sosf.modules.value_operator import SFValueOperator
from torchrl_sosf.objectives._checks import check_batch

__all__ = ["SFRewardLoss"]

LOSS_FUNCTIONS = ("l2", "l1", "smooth_l1")
REDUCTIONS = ("mean", "sum", "none")


def _check_loss_options(
    value_operator: SFValueOperator, beta: float | None, loss_function: str, reduction: str
) -> float:
    """Validates the options both SF losses take; returns ``beta`` (the operator's if None)."""
    beta = value_operator.beta if beta is None else float(beta)
    if not beta >= 0:
        raise ValueError(f"beta must be >= 0, got {beta}")
    if beta != 0 and value_operator.lambda_head is None:
        raise ValueError(f"beta={beta} needs a lambda_head, but the operator has none")
    if loss_function not in LOSS_FUNCTIONS:
        raise ValueError(f"loss_function must be one of {LOSS_FUNCTIONS}, got {loss_function!r}")
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    return beta


def _next_key(key: NestedKey) -> NestedKey:
    """``key`` under ``"next"``."""
    return ("next", key) if isinstance(key, str) else ("next", *key)


def _reward_regression(
    reward_model: SecondOrderReward,
    phi_next: torch.Tensor,
    reward: torch.Tensor,
    beta: float,
    loss_function: str,
    task: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(prediction, per-sample error)`` of Eq. 8: ``r ~ phi(s')^T o + beta phi^T A phi``
    (on each sample's reward row ``task`` for a multi-task reward)."""
    prediction = reward_model(phi_next, beta, task=task)
    return prediction, distance_loss(prediction, reward, loss_function)


def _read_task(tensordict: TensorDictBase, key: NestedKey, num: int, what: str) -> torch.Tensor:
    """The task ids of a batch of transitions, at ``key`` or ``("next", key)``."""
    task = tensordict.get(key, None)
    if task is None:
        task = tensordict.get(_next_key(key), None)
    if task is None:
        raise ValueError(
            f"the batch has no {key!r} entry (nor ('next', {key!r})): a multi-task loss "
            f"reads each transition's task id (int64, in [0, {num})) there; collect with "
            "an env that writes it, or change the key with set_keys(task_id=...)"
        )
    return task_index(task, num, key=key, batch_shape=tensordict.shape, what=what)


class SFRewardLoss(LossModule):
    """Reward-only loss of transfer to new goals (Section 4.4, Appendix E).

    On a trained :class:`~torchrl_sosf.modules.SFValueOperator`, transfer re-learns
    only the reward model: at construction this loss

    * re-initialises ``o``, ``L`` and ``R`` to ``init_value`` (the paper's ``0.1``),
      plus ``N(0, init_noise^2)`` noise when ``init_noise > 0``;
    * freezes every other parameter of the operator (``requires_grad=False``):
      the encoder, ``psi``, ``Lambda`` and the decoder keep their trained values;

    and its :meth:`forward` returns ``loss_reward``
    ``= (r - phi(s')^T o - beta phi(s')^T A phi(s'))^2`` (Eq. 8) on the frozen
    features ``phi(s')``, plus the detached ``reward_error`` (mean ``|error|``)
    when ``diagnostics`` is on. There are no target networks (nothing
    bootstraps), so no ``SoftUpdate`` / ``HardUpdate`` goes with it. Build it
    *after* loading the trained weights into the operator: loading later would
    overwrite the re-initialised ``o`` and ``A``.

    With a constant init, ``L`` and ``R`` have identical columns and gradient
    descent keeps them identical, so ``A = L R^T`` stays rank one;
    ``init_noise > 0`` breaks that symmetry.

    With a multi-task reward (``num_tasks=T``, the transfer of GPI) each
    transition's task id (int64, read at ``task_id`` or ``("next", task_id)``, in
    ``[0, T)``) selects the row it trains. ``num_new_tasks=n`` appends ``n`` rows
    for the new tasks (:meth:`~torchrl_sosf.modules.SecondOrderReward.add_tasks`,
    the same constant-plus-noise init) and leaves the trained rows as they are
    (batches of the new tasks give them no gradient); ``num_new_tasks=0``
    re-initialises every row.

    Args:
        value_operator (SFValueOperator): the trained model.

    Keyword Args:
        beta (float, optional): weight of the second-order term; defaults to the
            operator's ``beta``.
        loss_function (str): ``"l2"`` (default), ``"l1"`` or ``"smooth_l1"``.
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        init_value (float): the constant ``o``, ``L``, ``R`` restart from. Defaults
            to ``0.1``.
        init_noise (float): standard deviation of the noise added to it (``>= 0``).
            Defaults to ``0.0``.
        diagnostics (bool): also return ``reward_error``. Defaults to ``True``.
        num_new_tasks (int): rows to append to a multi-task reward before the
            re-initialisation. Defaults to ``0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> from torchrl_sosf.objectives import SFRewardLoss
        >>> op = make_sf_mlp(4, 3, feature_dim=5)
        >>> loss = SFRewardLoss(op, init_value=0.1)
        >>> sorted(n for n, p in op.named_parameters() if p.requires_grad)
        ['reward.L', 'reward.R', 'reward.o']
        >>> bool((op.reward.o == 0.1).all())
        True
        >>> data = TensorDict({
        ...     ("next", "observation"): torch.randn(8, 4),
        ...     ("next", "reward"): torch.randn(8, 1),
        ... }, [8])
        >>> out = loss(data)
        >>> sorted(out.keys())
        ['loss_reward', 'reward_error']
        >>> out["loss_reward"].backward()
        >>> op.encoder[0].weight.grad is None, op.reward.o.grad is not None
        (True, True)
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads (change them with :meth:`set_keys`).

        Attributes:
            reward (NestedKey): reward, read under ``"next"``. Defaults to ``"reward"``.
            priority_weight (NestedKey): importance weights, if present. Defaults
                to ``"priority_weight"``.
            task_id (NestedKey): task id of a multi-task reward's transitions, read
                at the root or under ``"next"``. Defaults to ``"task_id"``.
        """

        reward: NestedKey = "reward"
        priority_weight: NestedKey = "priority_weight"
        task_id: NestedKey = "task_id"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_reward"]
    # the losses each parameter group is trained by (one group: no alternation)
    GROUP_LOSSES = {"reward": ("loss_reward",)}

    def __init__(
        self,
        value_operator: SFValueOperator,
        *,
        beta: float | None = None,
        loss_function: str = "l2",
        reduction: str = "mean",
        init_value: float = 0.1,
        init_noise: float = 0.0,
        diagnostics: bool = True,
        num_new_tasks: int = 0,
    ) -> None:
        if not isinstance(value_operator, SFValueOperator):
            raise TypeError(
                f"value_operator must be an SFValueOperator, got {type(value_operator).__name__}"
            )
        beta = _check_loss_options(value_operator, beta, loss_function, reduction)
        for name, value in (("init_value", init_value), ("init_noise", init_noise)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if init_noise < 0:
            raise ValueError(f"init_noise must be >= 0 (a standard deviation), got {init_noise}")
        super().__init__()
        self.beta = beta
        self.loss_function = loss_function
        self.reduction = reduction
        self.diagnostics = diagnostics
        # not a child: only the reward model (below) is this loss's to train
        self.__dict__["value_operator"] = value_operator
        reward_model = value_operator.reward
        self.reward_model = reward_model
        if reward_model.multitask and value_operator.keys.task_id != "task_id":
            self.set_keys(task_id=value_operator.keys.task_id)
        if check_int("num_new_tasks", num_new_tasks, 0):
            # new rows for the new tasks; the trained rows keep their values
            reward_model.add_tasks(num_new_tasks, init_value=init_value, init_noise=init_noise)
            self._freeze_all_but_reward()
        else:
            self.reinitialise_(init_value, init_noise)

    def reinitialise_(self, init_value: float = 0.1, init_noise: float = 0.0) -> None:
        """Resets ``o``, ``L``, ``R`` to ``init_value`` (+ noise), freezes the rest."""
        self.reward_model.reinitialise_(init_value, init_noise)
        self._freeze_all_but_reward()

    def _freeze_all_but_reward(self) -> None:
        for p in self.value_operator.parameters():
            p.requires_grad_(False)
        for p in self.reward_model.parameters():
            p.requires_grad_(True)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [_next_key(key) for key in self.value_operator.observation_keys]
        keys.append(("next", self.tensor_keys.reward))
        if self.reward_model.multitask:
            keys.append(self.tensor_keys.task_id)
        return keys

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # in_keys is computed from tensor_keys on every access

    def make_value_estimator(self, value_type=None, **hyperparams):
        raise NotImplementedError("SFRewardLoss regresses rewards: it has no value estimator")

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """``{"reward": [o, L, R]}``, the only trainable parameters."""
        return {"reward": list(self.reward_model.parameters())}

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_reward`` on a batch of transitions; see the class docstring."""
        check_batch(self, tensordict, action=False)  # a missing key, named
        op = self.value_operator
        reward = tensordict.get(("next", self.tensor_keys.reward)).reshape(tensordict.shape)
        task = None
        if self.reward_model.multitask:
            task = _read_task(
                tensordict, self.tensor_keys.task_id, self.reward_model.num_tasks, "reward rows"
            )
        with torch.no_grad():  # frozen features of s'; only o and A learn
            phi_next = op.features(*(tensordict.get(_next_key(k)) for k in op.observation_keys))
        prediction, err = _reward_regression(
            self.reward_model, phi_next, reward, self.beta, self.loss_function, task
        )
        weights = priority_weight(self, tensordict)
        if weights is not None:
            weights = weights.reshape(err.shape)
        out = {"loss_reward": reduce_loss(self, err, tensordict, weights)}
        if self.diagnostics:
            out["reward_error"] = (prediction - reward).detach().abs().mean()
        return TensorDict(out, [])
