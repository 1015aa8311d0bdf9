"""Temporally-extended epsilon-greedy exploration ("ez-greedy", Dabney et al., 2021).

Epsilon-greedy replaces single actions by random ones, so a random walk of ``n`` steps
moves only about ``sqrt(n)`` steps away: in a maze of rooms it rarely crosses a door.
ez-greedy draws, with probability ``eps``, a random action *and* a duration
``n ~ zeta(mu)`` (``P(n) ∝ n^-mu``, ``1 <= n <= max_duration``) and repeats that action
for the next ``n`` steps, ignoring the greedy policy meanwhile. Most durations are
short (with ``mu = 2``, ``n = 1`` in 61 % of the draws), a heavy tail is long, and the
share of random steps is higher than ``eps``.

:class:`EzGreedyModule` is a drop-in for TorchRL's ``EGreedyModule`` (it subclasses
it): the same arguments, the same ``eps`` buffer and ``step(frames)`` annealing, and it
acts only when the exploration type is ``RANDOM`` or unset.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Composite, TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule

from torchrl_sosf._validation import check_int, check_number

__all__ = ["EzGreedyModule", "zeta_probabilities"]


def zeta_probabilities(mu: float, max_duration: int) -> torch.Tensor:
    """``P(n) = n^-mu / sum_k k^-mu`` for ``n = 1 .. max_duration`` (index ``n - 1``).

    Examples:
        >>> p = zeta_probabilities(2.0, 100)
        >>> round(p[0].item(), 3), round(p.sum().item(), 6)
        (0.612, 1.0)
        >>> zeta_probabilities(0.0, 4)  # mu = 0: every duration equally likely
        tensor([0.2500, 0.2500, 0.2500, 0.2500], dtype=torch.float64)
    """
    check_number("mu", mu, minimum=0.0)
    check_int("max_duration", max_duration, 1)
    n = torch.arange(1, max_duration + 1, dtype=torch.float64)
    weights = n.pow(-float(mu))
    return weights / weights.sum()


class EzGreedyModule(EGreedyModule):
    """Temporally-extended epsilon-greedy: a random action held for a zeta-distributed time.

    At every call, each environment of the batch that is not holding a random action
    starts one with probability ``eps``: an action drawn from ``spec`` and a duration
    ``n`` from :func:`zeta_probabilities`; the action replaces the greedy one for this
    step and the ``n - 1`` steps after it. ``eps`` is annealed by ``step(frames)`` as
    in ``EGreedyModule``. ``n = 1`` always (``max_duration=1``) is ``EGreedyModule``.

    The held actions are the module's own state, one per environment of the batch it is
    called with (a new batch shape starts afresh); they are not checkpointed. An
    environment whose ``is_init_key`` entry (TorchRL's ``InitTracker``) is ``True`` drops
    its held action: a new episode starts with a fresh draw. Without that entry a hold
    may run into the next episode.

    Args:
        spec: the action spec (as for ``EGreedyModule``).
        eps_init: the probability to start a random hold at the start.
        eps_end: the probability at the end of the annealing.
        annealing_num_steps: frames over which ``eps`` goes from ``eps_init`` to ``eps_end``.

    Keyword Args:
        mu: the exponent of the zeta distribution of the durations (``>= 0``; Dabney et
            al. use 2). Larger: shorter holds.
        max_duration: the longest hold, in steps (``>= 1``).
        action_key: the action entry. Default ``"action"``.
        is_init_key: the entry that marks the first step of an episode, if present.
            Default ``"is_init"``.
        device: the module's device.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> explore = EzGreedyModule(OneHot(4), eps_init=1.0, eps_end=1.0, mu=0.0, max_duration=4)
        >>> greedy = TensorDict(action=torch.tensor([[1, 0, 0, 0]]), batch_size=[1])
        >>> actions, left = [], []
        >>> for _ in range(10):  # eps = 1: random actions only, each held 1-4 steps
        ...     actions.append(explore(greedy.clone())["action"].argmax(-1).item())
        ...     left.append(explore.remaining.item())  # steps the hold still has to run
        >>> actions
        [3, 3, 0, 0, 2, 0, 1, 1, 1, 1]
        >>> left
        [1, 0, 1, 0, 0, 0, 0, 2, 1, 0]
        >>> EzGreedyModule(OneHot(4), max_duration=0)
        Traceback (most recent call last):
        ...
        ValueError: max_duration must be a positive int, got 0
    """

    def __init__(
        self,
        spec: TensorSpec,
        eps_init: float = 1.0,
        eps_end: float = 0.1,
        annealing_num_steps: int = 1000,
        *,
        mu: float = 2.0,
        max_duration: int = 100,
        action_key: NestedKey = "action",
        is_init_key: NestedKey | None = "is_init",
        device: torch.device | None = None,
    ):
        probs = zeta_probabilities(mu, max_duration)  # validates mu and max_duration
        super().__init__(
            spec,
            float(eps_init),
            eps_end,
            annealing_num_steps,
            action_key=action_key,
            device=device,
        )
        if self.spec is None:
            raise ValueError("spec must be the action spec; got None")
        self.mu = float(mu)
        self.max_duration = int(max_duration)
        self.is_init_key = is_init_key
        # the state of the holds: not buffers (not checkpointed, not synced to workers)
        self._duration_probs = probs.float()
        self.held: torch.Tensor | None = None
        self.remaining: torch.Tensor | None = None

    def reset_holds(self) -> None:
        """Drop every held action (the next call draws afresh for all environments)."""
        self.held = self.remaining = None

    def _sample_durations(self, count: int, device: torch.device) -> torch.Tensor:
        index = torch.multinomial(self._duration_probs, count, replacement=True)
        return (index + 1).to(device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        key = self.action_key
        if isinstance(key, tuple) and len(key) > 1:
            action_td, key = tensordict.get(key[:-1]), key[-1]
        else:
            action_td = tensordict
        action = action_td.get(key)
        batch = action_td.shape
        device = self.eps.device
        if self.remaining is None or self.remaining.shape != batch or self.held is None:
            self.held = torch.zeros_like(action)
            self.remaining = torch.zeros(batch, dtype=torch.long, device=device)
        if self.is_init_key is not None:
            is_init = tensordict.get(self.is_init_key, None)
            if is_init is not None:
                is_init = is_init.reshape(batch).to(device)
                self.remaining = self.remaining.masked_fill(is_init, 0)
        holding = self.remaining > 0
        start = ~holding & (torch.rand(batch, device=device) < self.eps)
        if start.any():
            spec = self.spec[self.action_key] if isinstance(self.spec, Composite) else self.spec
            if spec.shape != action.shape:
                spec = spec.expand(action.shape)
            fresh = spec.rand().to(action.device)
            self.held = torch.where(expand_as_right(start, action), fresh, self.held)
            durations = self._sample_durations(int(start.sum()), device)
            self.remaining = self.remaining.masked_scatter(start, durations)
        random = holding | start
        action = torch.where(expand_as_right(random, action), self.held, action)
        self.remaining = torch.where(random, self.remaining - 1, self.remaining)
        action_td.set(key, action)
        return tensordict
