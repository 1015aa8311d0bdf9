"""``SFValueOperator``: a TensorDict Q-value policy built from successor features."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, Composite, OneHot, TensorSpec, Unbounded

from torchrl_sosf._compat import ArgmaxQValueModule
from torchrl_sosf._validation import check_int, is_int
from torchrl_sosf.modules.keys import SFKeys
from torchrl_sosf.modules.packed import packed_size
from torchrl_sosf.modules.reward import SecondOrderReward, task_index

__all__ = ["SFValueOperator", "GreedyQValueModule"]

_ACTION_SPACES = ("one-hot", "categorical")
_HEADS = ("psi_head", "lambda_head")
# what the psi / Lambda heads read: phi (the paper's) or the encoder's layer before it
HEAD_INPUTS = ("phi", "hidden")


class GreedyQValueModule(ArgmaxQValueModule):
    """TorchRL's ``QValueModule`` that picks exactly one action, also on ties.

    ``QValueModule``'s one-hot action is ``value == value.max()``: on an exact tie
    (e.g. an untrained model with ``o = 0``) it has several ones, which a one-hot
    action spec (and an env such as ``ReacherEnv``) rejects. Here the one-hot action
    is that of ``argmax`` (the first maximal action, as for ``"categorical"``) and
    ``chosen_action_value`` is gathered at it. Everything else (action masks, specs,
    keys) is ``QValueModule``'s.

    Examples:
        >>> import torch
        >>> from torchrl.modules import QValueModule
        >>> from torchrl_sosf.modules import GreedyQValueModule
        >>> tie = torch.tensor([[1.0, 3.0, 3.0]])
        >>> QValueModule("one-hot")(tie)[0].tolist()  # two ones
        [[0, 1, 1]]
        >>> action, value, chosen = GreedyQValueModule("one-hot")(tie)
        >>> action.tolist(), chosen.tolist()
        ([[0, 1, 0]], [[3.0]])
    """

    # the overrides of QValueModule's private methods live in _compat.ArgmaxQValueModule


class _OutputSpec:
    """``spec`` and ``action_spec`` of a Q-value module writing at ``self.keys``.

    Shared by :class:`SFValueOperator` and :class:`~torchrl_sosf.modules.GPIPolicy`;
    ``set_keys`` calls :meth:`_set_output_spec` after renaming.
    """

    keys: SFKeys
    _spec: Composite

    def _set_output_spec(self, action: TensorSpec, num_actions: int) -> None:
        k = self.keys
        spec = Composite()
        spec[k.action] = action
        spec[k.action_value] = Unbounded(num_actions)
        spec[k.chosen_action_value] = Unbounded(1)
        self._spec = spec

    @property
    def spec(self) -> Composite:
        """Output spec (``action``, ``action_value``, ``chosen_action_value``)."""
        return self._spec

    @property
    def action_spec(self) -> TensorSpec:
        """Spec of the ``action`` entry, e.g. for ``EGreedyModule(spec=...)``."""
        return self._spec[self.keys.action]


class SFValueOperator(_OutputSpec, TensorDictModuleBase):
    """Successor-feature Q-value operator, a drop-in for TorchRL's ``QValueActor``.

    Composed like ``QValueActor``: the SF heads compute, for observations read at
    ``in_keys``::

        phi    = encoder(observation)                      [..., z]
        psi    = psi_head(phi.detach())                    [..., A, z]
        lambda = lambda_head(phi.detach())                 [..., A, z(z+1)/2]  (packed)
        action_value = psi^T o + beta * tr(A Lambda)       [..., A]

    and a :class:`GreedyQValueModule` (TorchRL's ``QValueModule``, one action on
    ties) turns ``action_value`` into::

        action = one-hot (or categorical) argmax of action_value
        chosen_action_value = action_value of that action   [..., 1]

    All of them are written into the tensordict, at the keys of :attr:`keys`
    (an :class:`~torchrl_sosf.modules.SFKeys`, changed with :meth:`set_keys`). With
    an ``action_mask`` key, masked actions are never chosen (``QValueModule``
    semantics: their ``action_value`` is written as the dtype's lowest value). The
    operator can be placed wherever TorchRL expects a ``QValueActor``: as a
    collector policy, followed by an ``EGreedyModule`` in a ``TensorDictSequential``,
    or wrapped by :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`.

    The heads always receive ``phi.detach()``, so no TD loss on ``psi`` or
    ``Lambda`` can change the encoder (Section 3.2 of the paper). With
    ``head_input="hidden"`` they read the encoder's layer before ``phi`` instead
    (detached the same way).

    **Several policies** (``num_policies=P``, for transfer by GPI): the heads
    predict the successor features of ``P`` policies at once, policy ``k`` being
    the greedy policy of task ``k`` (reward row ``k`` of a
    ``SecondOrderReward(num_tasks>=P)``)::

        psi    = psi_head(phi.detach())                    [..., P, A, z]
        lambda = lambda_head(phi.detach())                 [..., P, A, z(z+1)/2]
        action_value = Q_{k,k} = psi_k^T o_k + beta tr(A_k Lambda_k)   [..., A]

    with ``k`` read from ``task_key`` (int64, the batch shape, in ``[0, P)``).
    The heads run once for all policies (one batched computation);
    :class:`~torchrl_sosf.modules.GPIPolicy` acts on the maximum over the
    policies instead.

    Args:
        encoder (nn.Module): maps the ``in_keys`` tensors to features ``phi``
            [..., z]. ``nn.Identity()`` with one-hot observations is a tabular model.
        psi_head (nn.Module): maps ``phi`` to ``[..., A * z]`` or ``[..., A, z]``.
        lambda_head (nn.Module or None): maps ``phi`` to ``[..., A * z(z+1)/2]`` or
            ``[..., A, z(z+1)/2]`` (the packed upper triangle, see
            :mod:`torchrl_sosf.modules.packed`). May be ``None`` when ``beta == 0``;
            with ``beta == 0`` it is never evaluated.
        reward (SecondOrderReward): holds ``o`` and ``A = L R^T``.
        num_actions (int): number of discrete actions ``A``.

    Keyword Args:
        beta (float): weight of the second-order term; ``0`` is the linear SF
            baseline (same code). Defaults to ``1.0``.
        decoder (nn.Module, optional): maps ``phi`` back to the observation, for the
            reconstruction loss. ``None`` disables reconstruction.
        in_keys (sequence of NestedKey): observation keys, passed to the encoder in
            this order. Defaults to ``("observation",)``; a nested key goes inside a
            list, e.g. ``[("agent", "observation")]``.
        action_space (str): ``"one-hot"`` (default) or ``"categorical"``.
        action_mask_key (NestedKey, optional): boolean mask [..., A] of the allowed
            actions, as ``QValueActor(action_mask_key=...)``. Defaults to ``None``
            (no mask).
        num_policies (int, optional): ``P``, the number of policies (tasks) whose
            successor features the heads predict; ``None`` (default) is the
            single-policy operator (no policy dim, no task read).
        task_key (NestedKey): where the task id of each sample is read when
            ``num_policies`` is set. Defaults to ``"task_id"``.
        head_input (str): what ``psi_head`` and ``lambda_head`` read: ``"phi"``
            (default, the paper's) or ``"hidden"``, the encoder's layer before ``phi``
            (an encoder with ``encode(*obs) -> (phi, hidden)``, as
            :class:`~torchrl_sosf.modules.PixelEncoder`): the heads then read a wide
            code, as a DQN's Q layer does, rather than the narrow ``phi`` whose outer
            product ``Lambda`` predicts. ``phi`` stays the reward's and the targets'
            feature.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from torchrl_sosf.modules import SFValueOperator, SecondOrderReward
        >>> z, n_actions, n_obs = 3, 2, 5
        >>> op = SFValueOperator(
        ...     encoder=nn.Linear(n_obs, z),
        ...     psi_head=nn.Linear(z, n_actions * z),
        ...     lambda_head=nn.Linear(z, n_actions * z * (z + 1) // 2),
        ...     reward=SecondOrderReward(z),
        ...     num_actions=n_actions,
        ... )
        >>> td = op(TensorDict({"observation": torch.randn(7, n_obs)}, [7]))
        >>> td["psi"].shape, td["lambda"].shape, td["action_value"].shape
        (torch.Size([7, 2, 3]), torch.Size([7, 2, 6]), torch.Size([7, 2]))
        >>> td["action"].sum(-1).unique().tolist()
        [1]
        >>> op.set_keys(action_mask="mask")  # only action 1 is allowed
        >>> td = op(td.set("mask", torch.tensor([[False, True]]).expand(7, 2)))
        >>> td["action"].argmax(-1).unique().tolist()
        [1]

        Two policies, one per task; each sample acts with the policy of its task:

        >>> op2 = SFValueOperator(
        ...     encoder=nn.Linear(n_obs, z),
        ...     psi_head=nn.Linear(z, 2 * n_actions * z),
        ...     lambda_head=nn.Linear(z, 2 * n_actions * z * (z + 1) // 2),
        ...     reward=SecondOrderReward(z, num_tasks=2),
        ...     num_actions=n_actions,
        ...     num_policies=2,
        ... )
        >>> td = TensorDict({"observation": torch.randn(7, n_obs),
        ...                  "task_id": torch.tensor([0, 1, 1, 0, 1, 0, 0])}, [7])
        >>> td = op2(td)
        >>> td["psi"].shape, td["lambda"].shape, td["action_value"].shape
        (torch.Size([7, 2, 2, 3]), torch.Size([7, 2, 2, 6]), torch.Size([7, 2]))
        >>> q_1 = op2.reward.value(td["psi"][1, 1], td["lambda"][1, 1], task=torch.tensor(1))
        >>> bool(torch.allclose(td["action_value"][1], q_1))
        True
    """

    def __init__(
        self,
        encoder: nn.Module,
        psi_head: nn.Module,
        lambda_head: nn.Module | None,
        reward: SecondOrderReward,
        num_actions: int,
        *,
        beta: float = 1.0,
        decoder: nn.Module | None = None,
        in_keys: Sequence[NestedKey] = ("observation",),
        action_space: str = "one-hot",
        action_mask_key: NestedKey | None = None,
        num_policies: int | None = None,
        task_key: NestedKey = "task_id",
        head_input: str = "phi",
    ) -> None:
        super().__init__()
        num_actions = check_int("num_actions", num_actions, 1)
        if not isinstance(reward, SecondOrderReward):
            raise TypeError(f"reward must be a SecondOrderReward, got {type(reward).__name__}")
        if num_policies is not None:
            if not is_int(num_policies) or num_policies < 1:
                raise ValueError(
                    f"num_policies must be a positive int (None: one policy), got {num_policies!r}"
                )
            num_policies = int(num_policies)
            if reward.num_tasks is None or reward.num_tasks < num_policies:
                raise ValueError(
                    f"reward must have num_tasks >= num_policies ({num_policies}): one reward "
                    f"row per policy's task, got num_tasks={reward.num_tasks} (build "
                    f"SecondOrderReward(..., num_tasks={num_policies}))"
                )
        elif reward.num_tasks is not None:
            raise ValueError(
                f"a multi-task reward (num_tasks={reward.num_tasks}) needs num_policies: "
                "pass num_policies=P (one psi / Lambda head per task), or use "
                "SecondOrderReward(..., num_tasks=None)"
            )
        beta = float(beta)
        if not beta >= 0 or beta != beta:
            raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
        if beta != 0 and lambda_head is None:
            raise ValueError("lambda_head is required when beta != 0 (got None)")
        if action_space not in _ACTION_SPACES:
            raise ValueError(f"action_space must be one of {_ACTION_SPACES}, got {action_space!r}")
        # a plain string is one key; a nested key must be given inside a list
        in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one observation key")

        if head_input not in HEAD_INPUTS:
            raise ValueError(f"head_input must be one of {HEAD_INPUTS}, got {head_input!r}")
        if head_input == "hidden" and not callable(getattr(encoder, "encode", None)):
            raise ValueError(
                f"head_input='hidden' needs an encoder with an encode(*observations) -> "
                f"(phi, hidden) method (e.g. PixelEncoder); {type(encoder).__name__} has none"
            )
        self.head_input = head_input
        self.encoder = encoder
        self.psi_head = psi_head
        self.lambda_head = lambda_head
        self.reward = reward
        self.decoder = decoder
        self.num_actions = num_actions
        self.feature_dim = reward.feature_dim
        self.beta = beta
        self.action_space = action_space
        self.observation_keys = in_keys
        self.num_policies = num_policies
        self.set_keys(action_mask=action_mask_key, task_id=task_key)

    # -- keys -------------------------------------------------------------------
    def set_keys(self, **keys: NestedKey | None) -> None:
        """Renames the entries the operator writes (and the action mask it reads).

        Keyword names are the fields of :class:`~torchrl_sosf.modules.SFKeys`
        (``phi``, ``psi``, ``lambda_``, ``action_value``, ``action``,
        ``chosen_action_value``, ``action_mask``, ``task_id``); exploration modules
        built after the call follow the new keys. The observation keys are
        ``in_keys`` of the constructor.
        """
        self.keys = getattr(self, "keys", SFKeys()).replace(**keys)
        k = self.keys
        self.in_keys = list(self.observation_keys)
        if self.num_policies is not None:
            self.in_keys.append(k.task_id)
        if k.action_mask is not None:
            self.in_keys.append(k.action_mask)
        out_keys: list[NestedKey] = [k.phi, k.psi]
        if self.beta != 0:
            out_keys.append(k.lambda_)
        self.out_keys = out_keys + [k.action_value, k.action, k.chosen_action_value]
        self._set_output_spec(self.action_spec_leaf(), self.num_actions)
        self.qvalue = self.make_action_selector(k)

    def action_spec_leaf(self) -> TensorSpec:
        """``OneHot(A)`` or ``Categorical(A)``, following ``action_space``."""
        n = self.num_actions
        return OneHot(n) if self.action_space == "one-hot" else Categorical(n)

    def make_action_selector(self, keys: SFKeys | None = None) -> GreedyQValueModule:
        """The :class:`GreedyQValueModule` that reads ``keys.action_value`` (and the
        mask) and writes the action entries; exploration modules use one too."""
        keys = self.keys if keys is None else keys
        return GreedyQValueModule(
            self.action_space,
            action_value_key=keys.action_value,
            action_mask_key=keys.action_mask,
            out_keys=[keys.action, keys.action_value, keys.chosen_action_value],
            spec=self.action_spec_leaf(),
        )

    @property
    def packed_lambda_size(self) -> int:
        return packed_size(self.feature_dim)

    # -- pieces, reused by the loss with functional (target) parameters ---------
    def features(self, *observations: torch.Tensor) -> torch.Tensor:
        """``phi`` [..., z] for the observation tensors (in ``in_keys`` order)."""
        return self.encode(*observations)[0]

    def encode(
        self, *observations: torch.Tensor, encoder: nn.Module | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``phi`` [..., z] and the heads' input: ``phi`` itself (``head_input="phi"``,
        the same tensor) or the encoder's layer before ``phi`` (``"hidden"``).

        ``encoder`` (default: :attr:`encoder`) is another module of the same kind,
        e.g. the loss's lagged copy.
        """
        encoder = self.encoder if encoder is None else encoder
        try:
            if self.head_input == "hidden":
                phi, head_in = cast(Any, encoder).encode(*observations)  # checked in __init__
            else:
                phi = head_in = encoder(*observations)
        except RuntimeError as err:
            shapes = [tuple(o.shape) for o in observations]
            raise ValueError(
                f"the encoder could not process observations of shape {shapes} read "
                f"from in_keys={self.observation_keys}: {err}. Check that the observation "
                "size matches the encoder's input size (e.g. the env variant and the model "
                "observation_dim)."
            ) from err
        if phi.shape[-1] != self.feature_dim:
            raise ValueError(
                f"the encoder returned features of size {phi.shape[-1]}, but the reward "
                f"model has feature_dim (z) = {self.feature_dim}"
            )
        return phi, head_in

    def reshape_head(self, out: torch.Tensor, head: str, batch_shape: torch.Size) -> torch.Tensor:
        """A head's raw output as ``[*batch_shape, A, width]`` (``width`` = z or z(z+1)/2).

        ``head`` is ``"psi_head"`` or ``"lambda_head"``; its output may be
        ``[*batch_shape, A * width]`` or already ``[*batch_shape, A, width]``, where
        ``batch_shape`` is that of ``phi`` without its last dim. The loss applies it
        to the outputs of the lagged (target) copies of the heads. With
        ``num_policies=P`` the result is ``[*batch_shape, P, A, width]``, from
        ``[*batch_shape, P * A * width]`` or ``[*batch_shape, P, A, width]``.

        Examples:
            >>> import torch
            >>> from torchrl_sosf.modules import make_sf_mlp
            >>> op = make_sf_mlp(4, num_actions=2, feature_dim=3)
            >>> op.reshape_head(torch.zeros(5, 2 * 6), "lambda_head", torch.Size([5])).shape
            torch.Size([5, 2, 6])
        """
        if head not in _HEADS:
            raise ValueError(f"head must be one of {_HEADS}, got {head!r}")
        width = self.feature_dim if head == "psi_head" else self.packed_lambda_size
        dims = (self.num_actions, width)
        if self.num_policies is not None:
            dims = (self.num_policies, *dims)
        if out.shape[len(batch_shape) :] == dims:
            return out
        if out.shape[-1] == math.prod(dims):
            return out.unflatten(-1, dims)
        flat = " * ".join(map(str, dims))
        raise ValueError(
            f"{head} must output [..., {flat}] or [..., {', '.join(map(str, dims))}], "
            f"got {tuple(out.shape)}"
        )

    def successor_features(self, head_in: torch.Tensor, detach: bool = True) -> torch.Tensor:
        """``psi`` [..., A, z] (or [..., P, A, z]) from the heads' input (``phi``, or the
        hidden layer: the second output of :meth:`encode`), detached (``detach=False``:
        not, so that gradients reach the encoder)."""
        x = head_in.detach() if detach else head_in
        return self.reshape_head(self.psi_head(x), "psi_head", head_in.shape[:-1])

    def second_moments(self, head_in: torch.Tensor, detach: bool = True) -> torch.Tensor:
        """Packed ``Lambda`` [..., A, z(z+1)/2] (or [..., P, A, ...]) from the heads'
        input, detached (``detach=False``: not)."""
        if self.lambda_head is None:
            raise RuntimeError("this operator has no lambda_head (beta=0)")
        x = head_in.detach() if detach else head_in
        return self.reshape_head(self.lambda_head(x), "lambda_head", head_in.shape[:-1])

    def action_values(
        self,
        psi: torch.Tensor,
        packed_lambda: torch.Tensor | None,
        beta: float | None = None,
        task: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``Q = psi^T o + beta tr(A Lambda)`` [..., A] (Eq. 2).

        With ``num_policies``, ``psi`` is [..., P, A, z] and ``task`` (int64 [...],
        in ``[0, P)``) is required: the values are ``Q_{k,k}`` of policy ``k =
        task`` under reward row ``k``.
        """
        beta = self.beta if beta is None else beta
        if self.num_policies is None:
            return self.reward.value(psi, packed_lambda, beta)
        if task is None:
            raise ValueError(
                f"task is required by an operator with num_policies={self.num_policies} "
                f"(the {self.keys.task_id!r} entry)"
            )
        task = task_index(task, self.num_policies, key=self.keys.task_id, what="policies")
        psi = self.select_policy(psi, task)
        if packed_lambda is not None:
            packed_lambda = self.select_policy(packed_lambda, task)
        return self.reward.value(psi, packed_lambda, beta, task=task)

    @staticmethod
    def select_policy(values: torch.Tensor, policy: torch.Tensor) -> torch.Tensor:
        """``values[..., policy, :, :]``: [..., P, A, w] and index [...] -> [..., A, w]."""
        index = policy[..., None, None, None].expand(*policy.shape, 1, *values.shape[-2:])
        return values.gather(-3, index).squeeze(-3)

    def read_task(self, tensordict: TensorDictBase, num: int | None = None) -> torch.Tensor:
        """The task ids [*batch] at ``keys.task_id``, checked to lie in ``[0, num)``.

        ``num`` defaults to ``num_policies``. A missing entry, a float dtype or an
        id out of range raises a ``ValueError`` naming the key and the range.
        """
        key = self.keys.task_id
        num = self.num_policies if num is None else num
        if num is None:
            raise ValueError("this operator has one policy (num_policies=None): it reads no task")
        task = tensordict.get(key, None)
        if task is None:
            raise ValueError(
                f"the tensordict has no {key!r} entry: an operator with num_policies={num} "
                f"reads each sample's task id (int64, in [0, {num})) there; have the env "
                "write it, or change the key with task_key= / set_keys(task_id=...)"
            )
        return task_index(
            task,
            num,
            key=key,
            batch_shape=tensordict.shape,
            what="policies" if num == self.num_policies else "reward rows",
        )

    def policy_values(
        self,
        psi: torch.Tensor,
        packed_lambda: torch.Tensor | None,
        task: torch.Tensor,
        *,
        reward: SecondOrderReward | None = None,
        beta: float | None = None,
    ) -> torch.Tensor:
        """``Q_i(s, a) = psi_i^T o_t + beta tr(A_t Lambda_i)`` [..., P, A] of *every* policy.

        ``psi`` [..., P, A, z] and ``packed_lambda`` [..., P, A, z(z+1)/2] (``None``
        when ``beta == 0``) as written by a multi-policy operator; ``t = task``
        (int64 [...]) is each sample's row of ``reward`` (default: the operator's).
        :class:`~torchrl_sosf.modules.GPIPolicy` takes the maximum over ``i``.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_sosf.modules import make_sf_mlp
            >>> op = make_sf_mlp(4, num_actions=3, feature_dim=5, num_policies=2)
            >>> task = torch.tensor([0, 1])
            >>> td = op(TensorDict({"observation": torch.randn(2, 4), "task_id": task}, [2]))
            >>> q = op.policy_values(td["psi"], td["lambda"], task)
            >>> q.shape  # [batch, P, A]
            torch.Size([2, 2, 3])
            >>> bool(torch.allclose(q[1, 1], td["action_value"][1]))  # Q_{1,1}: the operator's
            True
        """
        reward = self.reward if reward is None else reward
        return reward.value(psi, packed_lambda, self.beta if beta is None else beta, task=task)

    def evaluate(
        self,
        tensordict: TensorDictBase,
        values: Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor],
        *,
        keys: SFKeys | None = None,
        selector: GreedyQValueModule | None = None,
    ) -> TensorDictBase:
        """Writes ``phi``, ``psi`` (and ``lambda``), ``action_value = values(psi,
        lambda)`` and the greedy action into ``tensordict``.

        The one forward pass of the operator and of
        :class:`~torchrl_sosf.modules.GPIPolicy`: the observations are read at
        ``in_keys``, the entries written at ``keys`` (default: the operator's), and
        ``selector`` (default: the operator's ``GreedyQValueModule``) turns
        ``action_value`` [..., A] into ``action`` and ``chosen_action_value``.
        ``lambda`` is computed (and passed to ``values``) only when ``beta != 0``,
        ``None`` otherwise.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_sosf.modules import make_sf_mlp
            >>> op = make_sf_mlp(4, num_actions=3, feature_dim=5)
            >>> td = TensorDict({"observation": torch.randn(6, 4)}, [6])
            >>> td = op.evaluate(td, lambda psi, lam: op.action_values(psi, lam))
            >>> bool(torch.equal(td["action_value"], op(td.clone())["action_value"]))
            True
        """
        k = self.keys if keys is None else keys
        phi, head_in = self.encode(*(tensordict.get(key) for key in self.observation_keys))
        psi = self.successor_features(head_in)
        tensordict.set(k.phi, phi)
        tensordict.set(k.psi, psi)
        packed_lambda = None
        if self.beta != 0:
            packed_lambda = self.second_moments(head_in)
            tensordict.set(k.lambda_, packed_lambda)
        tensordict.set(k.action_value, values(psi, packed_lambda))
        return (self.qvalue if selector is None else selector)(tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        task = None if self.num_policies is None else self.read_task(tensordict)
        return self.evaluate(
            tensordict, lambda psi, packed_lambda: self.action_values(psi, packed_lambda, task=task)
        )
