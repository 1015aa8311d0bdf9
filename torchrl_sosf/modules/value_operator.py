"""``SFValueOperator``: a TensorDict Q-value policy built from successor features."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, Composite, OneHot, Unbounded

from torchrl_sosf.modules.packed import packed_size
from torchrl_sosf.modules.reward import SecondOrderReward

__all__ = ["SFValueOperator"]

_ACTION_SPACES = ("one-hot", "categorical")


class SFValueOperator(TensorDictModuleBase):
    """Successor-feature Q-value operator, a drop-in for TorchRL's ``QValueActor``.

    Computes, for observations read at ``in_keys``::

        phi    = encoder(observation)                      [..., z]
        psi    = psi_head(phi)                             [..., A, z]
        lambda = lambda_head(phi)                          [..., A, z(z+1)/2]  (packed)
        action_value = psi^T o + beta * tr(A Lambda)       [..., A]
        action = one-hot argmax of action_value            [..., A]
        chosen_action_value = max of action_value          [..., 1]

    and writes all of them into the tensordict. It can be placed wherever TorchRL
    expects a ``QValueActor``: as a collector policy, followed by an
    ``EGreedyModule`` in a ``TensorDictSequential``, or wrapped by
    :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`.

    The heads receive ``phi.detach()`` when ``detach_features`` is ``True``
    (default), so no TD loss on ``psi`` or ``Lambda`` can change the encoder
    (Section 3.2 of the paper).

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
        detach_features (bool): feed the heads with ``phi.detach()``. Defaults to ``True``.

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
        detach_features: bool = True,
    ) -> None:
        super().__init__()
        if not isinstance(num_actions, int) or isinstance(num_actions, bool) or num_actions <= 0:
            raise ValueError(f"num_actions must be a positive int, got {num_actions!r}")
        if not isinstance(reward, SecondOrderReward):
            raise TypeError(f"reward must be a SecondOrderReward, got {type(reward).__name__}")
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

        self.encoder = encoder
        self.psi_head = psi_head
        self.lambda_head = lambda_head
        self.reward = reward
        self.decoder = decoder
        self.num_actions = num_actions
        self.feature_dim = reward.feature_dim
        self.beta = beta
        self.action_space = action_space
        self.detach_features = detach_features

        self.in_keys = in_keys
        out_keys: list[NestedKey] = ["phi", "psi"]
        if beta != 0:
            out_keys.append("lambda")
        out_keys += ["action_value", "action", "chosen_action_value"]
        self.out_keys = out_keys

        action_spec = OneHot(num_actions) if action_space == "one-hot" else Categorical(num_actions)
        self._spec = Composite(
            action=action_spec,
            action_value=Unbounded(num_actions),
            chosen_action_value=Unbounded(1),
        )

    @property
    def spec(self) -> Composite:
        """Output spec (``action``, ``action_value``, ``chosen_action_value``)."""
        return self._spec

    @property
    def action_spec(self):
        """Spec of the ``action`` entry, e.g. for ``EGreedyModule(spec=...)``."""
        return self._spec["action"]

    @property
    def packed_lambda_size(self) -> int:
        return packed_size(self.feature_dim)

    # -- pieces, reused by the loss with functional (target) parameters ---------
    def features(self, *observations: torch.Tensor) -> torch.Tensor:
        """``phi`` [..., z] for the observation tensors (in ``in_keys`` order)."""
        try:
            phi = self.encoder(*observations)
        except RuntimeError as err:
            shapes = [tuple(o.shape) for o in observations]
            raise ValueError(
                f"the encoder could not process observations of shape {shapes} read "
                f"from in_keys={self.in_keys}: {err}. Check that the observation size "
                "matches the encoder's input size (e.g. the env variant and the model "
                "observation_dim)."
            ) from err
        if phi.shape[-1] != self.feature_dim:
            raise ValueError(
                f"the encoder returned features of size {phi.shape[-1]}, but the reward "
                f"model has feature_dim (z) = {self.feature_dim}"
            )
        return phi

    def _reshape_head(self, out: torch.Tensor, width: int, name: str, lead: torch.Size):
        if out.shape[len(lead) :] == (self.num_actions, width):
            return out
        if out.shape[-1] == self.num_actions * width:
            return out.unflatten(-1, (self.num_actions, width))
        raise ValueError(
            f"{name} must output [..., {self.num_actions} * {width}] or "
            f"[..., {self.num_actions}, {width}], got {tuple(out.shape)}"
        )

    def successor_features(self, phi: torch.Tensor) -> torch.Tensor:
        """``psi`` [..., A, z]."""
        inp = phi.detach() if self.detach_features else phi
        return self._reshape_head(self.psi_head(inp), self.feature_dim, "psi_head", phi.shape[:-1])

    def second_moments(self, phi: torch.Tensor) -> torch.Tensor:
        """Packed ``Lambda`` [..., A, z(z+1)/2]."""
        if self.lambda_head is None:
            raise RuntimeError("this operator has no lambda_head (beta=0)")
        inp = phi.detach() if self.detach_features else phi
        return self._reshape_head(
            self.lambda_head(inp), self.packed_lambda_size, "lambda_head", phi.shape[:-1]
        )

    def action_values(
        self,
        psi: torch.Tensor,
        packed_lambda: torch.Tensor | None,
        beta: float | None = None,
    ) -> torch.Tensor:
        """``Q = psi^T o + beta tr(A Lambda)`` [..., A] (Eq. 2)."""
        beta = self.beta if beta is None else beta
        return self.reward.value(psi, packed_lambda, beta)

    def greedy(self, action_value: torch.Tensor):
        """``(action, chosen_action_value)`` of the argmax, in the operator's action space."""
        index = action_value.argmax(-1)
        chosen = action_value.gather(-1, index.unsqueeze(-1))
        if self.action_space == "one-hot":
            action = nn.functional.one_hot(index, self.num_actions)
        else:
            action = index
        return action, chosen

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        phi = self.features(*(tensordict.get(key) for key in self.in_keys))
        psi = self.successor_features(phi)
        packed_lambda = self.second_moments(phi) if self.beta != 0 else None
        action_value = self.action_values(psi, packed_lambda)
        action, chosen = self.greedy(action_value)
        tensordict.set("phi", phi)
        tensordict.set("psi", psi)
        if packed_lambda is not None:
            tensordict.set("lambda", packed_lambda)
        tensordict.set("action_value", action_value)
        tensordict.set("action", action)
        tensordict.set("chosen_action_value", chosen)
        return tensordict
