"""``GPIPolicy``: generalised policy improvement over the policies of a multi-task operator."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_sosf.modules.keys import SFKeys
from torchrl_sosf.modules.reward import SecondOrderReward, task_index
from torchrl_sosf.modules.value_operator import GreedyQValueModule, SFValueOperator, _OutputSpec

__all__ = ["GPIPolicy"]


class GPIPolicy(_OutputSpec, TensorDictModuleBase):
    """Generalised policy improvement (Barreto et al., 2017) with second-order SFs.

    For an :class:`~torchrl_sosf.modules.SFValueOperator` with ``num_policies=P``
    (the successor features ``psi_i``, ``Lambda_i`` of the greedy policies of ``P``
    training tasks) and a reward row ``t`` per sample (its task, read at
    ``task_key``), the module computes the value of every policy under the
    sample's reward and acts greedily on their maximum::

        Q_i(s, a)    = psi_i(s, a)^T o_t + beta tr(A_t Lambda_i(s, a))   [..., P, A]
        action_value = max_i Q_i(s, a)                                   [..., A]
        gpi_index    = argmax_i Q_i(s, a)          (int64, the policy)    [..., A]
        action       = argmax_a action_value, chosen_action_value

    By the GPI theorem the resulting policy is at least as good on reward ``t`` as
    every ``pi_i``, when the ``Q_i`` are exact. Transfer to a new task appends a row
    (:meth:`SecondOrderReward.add_tasks`), fits it with
    :class:`~torchrl_sosf.objectives.SFRewardLoss` and acts with this module; the
    policies stay frozen. It also writes ``phi``, ``psi`` and ``lambda`` (all the
    policies), so :class:`~torchrl_sosf.modules.LambdaNoiseExploration` (built on
    this module) and TorchRL's ``EGreedyModule`` can follow it in a
    ``TensorDictSequential`` and a stock ``Collector``.

    Args:
        operator (SFValueOperator): a multi-policy operator (``num_policies`` set).

    Keyword Args:
        reward (SecondOrderReward, optional): the multi-task reward whose rows the
            task ids select; defaults to the operator's.
        task_key (NestedKey): where the task id (int64, batch shape, in
            ``[0, reward.num_tasks)``) is read. Defaults to ``"task_id"``.
        policy_of_task (sequence of int, optional): the ablation *without* GPI:
            task ``t`` acts with policy ``policy_of_task[t]`` alone (one entry per
            reward row; ``gpi_index`` is then that policy). ``None`` (default):
            the maximum over all policies.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.modules import EGreedyModule
        >>> from torchrl_sosf.modules import GPIPolicy, make_sf_mlp
        >>> op = make_sf_mlp(4, num_actions=3, feature_dim=5, num_policies=2)
        >>> new = op.reward.add_tasks(1)  # a new task: row 2, fitted during transfer
        >>> gpi = GPIPolicy(op)
        >>> td = TensorDict({"observation": torch.randn(6, 4),
        ...                  "task_id": torch.full((6,), 2)}, [6])
        >>> td = gpi(td)
        >>> td["psi"].shape, td["action_value"].shape, td["gpi_index"].shape
        (torch.Size([6, 2, 3, 5]), torch.Size([6, 3]), torch.Size([6, 3]))
        >>> q = op.reward.value(td["psi"], td["lambda"], task=td["task_id"])  # [6, 2, 3]
        >>> bool(torch.equal(td["action_value"], q.max(-2).values))
        True
        >>> policy = TensorDictSequential(gpi, EGreedyModule(gpi.action_spec, eps_init=0.5))
        >>> policy(td)["action"].sum(-1).tolist()
        [1, 1, 1, 1, 1, 1]
    """

    def __init__(
        self,
        operator: SFValueOperator,
        *,
        reward: SecondOrderReward | None = None,
        task_key: NestedKey = "task_id",
        policy_of_task: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(operator, SFValueOperator):
            raise TypeError(f"operator must be an SFValueOperator, got {type(operator).__name__}")
        if operator.num_policies is None:
            raise ValueError(
                "GPIPolicy needs an operator with several policies: build it with "
                "num_policies=P (got num_policies=None)"
            )
        self.operator = operator
        if reward is None or reward is operator.reward:
            self.__dict__["_reward"] = operator.reward  # already registered by the operator
        else:
            if not isinstance(reward, SecondOrderReward):
                raise TypeError(f"reward must be a SecondOrderReward, got {type(reward).__name__}")
            if reward.feature_dim != operator.feature_dim:
                raise ValueError(
                    f"reward.feature_dim ({reward.feature_dim}) must equal the operator's "
                    f"feature_dim ({operator.feature_dim})"
                )
            self.add_module("_reward", reward)
        if not self.reward.multitask:
            raise ValueError(
                "GPIPolicy needs a multi-task reward (SecondOrderReward(..., num_tasks=T)), "
                "got num_tasks=None"
            )
        self.policy_of_task: torch.Tensor | None
        if policy_of_task is None:
            self.policy_of_task = None
        else:
            table = torch.as_tensor(list(policy_of_task))
            self.policy_of_task = task_index(
                table, operator.num_policies, key="policy_of_task", what="policies"
            )
        self.gpi_index_key: NestedKey = "gpi_index"
        self.set_keys(task_id=task_key)

    # -- keys / specs, as the operator's --------------------------------------------
    @property
    def reward(self) -> SecondOrderReward:
        """The multi-task reward whose row ``task_id`` is evaluated."""
        return self._reward

    @property
    def beta(self) -> float:
        return self.operator.beta

    @property
    def lambda_head(self):
        return self.operator.lambda_head

    @property
    def num_policies(self) -> int:
        return self.operator.num_policies

    @property
    def num_tasks(self) -> int:
        """The number of reward rows, i.e. of task ids accepted."""
        return self.reward.num_tasks

    def set_keys(self, **keys: NestedKey | None) -> None:
        """Renames the entries read and written: the :class:`SFKeys` fields and ``gpi_index``.

        Starts from the operator's keys (its ``set_keys`` calls made before this
        module was built are followed).
        """
        gpi_index = keys.pop("gpi_index", None)
        if gpi_index is not None:
            self.gpi_index_key = gpi_index
        base: SFKeys = getattr(self, "keys", self.operator.keys)
        self.keys = base.replace(**keys)
        k = self.keys
        self.in_keys = [*self.operator.observation_keys, k.task_id]
        if k.action_mask is not None:
            self.in_keys.append(k.action_mask)
        out = [k.phi, k.psi] + ([k.lambda_] if self.beta != 0 else [])
        self.out_keys = out + [k.action_value, self.gpi_index_key, k.action, k.chosen_action_value]
        self._set_output_spec(self.operator.action_spec_leaf(), self.operator.num_actions)
        self.qvalue = self.make_action_selector(k)

    def make_action_selector(self, keys: SFKeys | None = None) -> GreedyQValueModule:
        """The operator's action selection on ``keys`` (default: this module's)."""
        return self.operator.make_action_selector(self.keys if keys is None else keys)

    # -- the maths -----------------------------------------------------------------
    def read_task(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Task ids [*batch], checked against the reward's ``num_tasks`` rows."""
        key = self.keys.task_id
        task = tensordict.get(key, None)
        if task is None:
            raise ValueError(
                f"the tensordict has no {key!r} entry: GPIPolicy reads each sample's task "
                f"id (int64, in [0, {self.num_tasks})) there; have the env write it, or "
                "change the key with task_key= / set_keys(task_id=...)"
            )
        return task_index(task, self.num_tasks, key=key, batch_shape=tensordict.shape)

    def policy_values(
        self, psi: torch.Tensor, packed_lambda: torch.Tensor | None, task: torch.Tensor
    ) -> torch.Tensor:
        """``Q_i(s, a)`` [..., P, A] of every policy under each sample's reward row
        (:meth:`SFValueOperator.policy_values` with this module's reward)."""
        return self.operator.policy_values(psi, packed_lambda, task, reward=self.reward)

    def gpi_values(
        self, psi: torch.Tensor, packed_lambda: torch.Tensor | None, task: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(max_i Q_i [..., A], argmax_i [..., A] int64)``; with ``policy_of_task``, the
        value of that one policy and its index."""
        q = self.policy_values(psi, packed_lambda, task)
        if self.policy_of_task is None:
            values, index = q.max(-2)
            return values, index
        policy = self.policy_of_task.to(task.device)[task]
        values = SFValueOperator.select_policy(q.unsqueeze(-1), policy).squeeze(-1)
        return values, policy.unsqueeze(-1).expand_as(values)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        task = self.read_task(tensordict)

        def values(psi: torch.Tensor, packed_lambda: torch.Tensor | None) -> torch.Tensor:
            best, index = self.gpi_values(psi, packed_lambda, task)
            tensordict.set(self.gpi_index_key, index)
            return best

        return self.operator.evaluate(tensordict, values, keys=self.keys, selector=self.qvalue)

    def extra_repr(self) -> str:
        ablation = (
            ""
            if self.policy_of_task is None
            else ", policy_of_task=" + str(self.policy_of_task.tolist())
        )
        return f"num_policies={self.num_policies}, num_tasks={self.num_tasks}{ablation}"
