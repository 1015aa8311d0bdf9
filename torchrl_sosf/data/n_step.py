"""``NStepReturns``: the n-step return of each transition, beside its one-step ``"next"``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn

from torchrl_sosf._validation import check_int

__all__ = ["NStepReturns"]


class NStepReturns(nn.Module):
    """Collector post-processing that writes n-step returns under ``out_key``.

    For a batch ``[*B, T]`` (time last, as TorchRL collectors return it) and each step
    ``t`` it adds, keeping every one-step ``"next"`` entry as it is:

    * ``(out_key, key)`` for each of ``observation_keys``: the observation ``s_{t+k}``
      (``("next", key)`` of step ``t + k - 1``);
    * ``(out_key, "reward")``: ``sum_{i<k} gamma^i r_{t+i}`` (``r_t`` is ``("next",
      "reward")`` of step ``t``), ``[*B, T, 1]``;
    * ``(out_key, "terminated")``: whether ``s_{t+k}`` is terminal, ``[*B, T, 1]``;
    * ``(out_key, "steps")``: ``k`` (int64, ``[*B, T, 1]``), so the bootstrap is
      ``gamma^k (1 - terminated) Q(s_{t+k}, .)``;
    * with ``path=True``, ``(out_key, "path", key)`` for each of ``observation_keys``: the
      observations ``s_{t+1}, ..., s_{t+n}`` of the window, ``[*B, T, n_steps, *obs]``
      (entries past ``k`` repeat ``s_{t+k}``; weight them by ``j < k``). The n-step
      successor-feature targets need them: ``psi(s_t, a_t) = sum_{j<k} gamma^j
      phi(s_{t+j+1}) + gamma^k (1 - terminated) psi(s_{t+k}, a*)``.

    ``k`` is ``n_steps`` unless the window ends sooner: at the first ``done`` step at
    or after ``t`` (a truncated episode bootstraps from its last observation, a
    terminated one does not), at the last step of the batch (as TorchRL's
    :class:`~torchrl.data.postprocs.MultiStep`, whose one-step ``"next"`` entries this
    one leaves alone), or before a step flagged by ``restart_key`` (an env restart:
    that step's ``"next"`` is a new episode's). Every window is an exact, shorter
    n-step target then, not a wrong one.

    Why beside ``"next"`` and not in place of it: the reward regression of
    :class:`~torchrl_sosf.objectives.SecondOrderSFLoss` and its one-step psi / Lambda TD
    losses need the one-step ``s'``; ``loss_q`` (``q_n_step=True``) reads these entries,
    and the n-step psi / Lambda targets (``sf_n_step=True``) read the ``path`` too.
    The path holds ``n_steps`` observations per transition: cheap for vector
    observations, ``n_steps`` times the replay memory for pixels.

    Args:
        n_steps (int): the longest window, ``>= 1`` (1 copies the one-step entries).
        gamma (float): the discount of the sum, in ``[0, 1]``; the loss must use the same.

    Keyword Args:
        observation_keys (sequence of NestedKey): the observations to shift. Defaults
            to ``("observation",)``.
        out_key (NestedKey): where the entries go. Defaults to ``"n_step"``.
        restart_key (NestedKey): the env-restart flag, read under ``"next"`` if
            present. Defaults to ``"env_restarted"``
            (:class:`~torchrl_sosf.envs.RestartingEnv`).
        path (bool): also write the window's observations under ``(out_key, "path")``
            (for ``SecondOrderSFLoss(sf_n_step=True)``). Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> data = TensorDict({
        ...     "observation": torch.arange(6.0).reshape(1, 6, 1),
        ...     ("next", "observation"): torch.arange(1.0, 7.0).reshape(1, 6, 1),
        ...     ("next", "reward"): torch.ones(1, 6, 1),
        ...     ("next", "done"): torch.tensor([[0, 0, 1, 0, 0, 0]]).bool().unsqueeze(-1),
        ...     ("next", "terminated"): torch.tensor([[0, 0, 1, 0, 0, 0]]).bool().unsqueeze(-1),
        ... }, [1, 6])
        >>> out = NStepReturns(3, gamma=0.5)(data)
        >>> out["n_step", "steps"].squeeze(-1).tolist()  # step 2 ends an episode
        [[3, 2, 1, 3, 2, 1]]
        >>> out["n_step", "reward"].squeeze(-1).tolist()
        [[1.75, 1.5, 1.0, 1.75, 1.5, 1.0]]
        >>> out["n_step", "observation"].squeeze(-1).tolist()  # s_{t+k}
        [[3.0, 3.0, 3.0, 6.0, 6.0, 6.0]]
        >>> out = NStepReturns(3, gamma=0.5, path=True)(data)
        >>> out["n_step", "path", "observation"][0, :3].squeeze(-1).tolist()  # s_{t+1..t+3}
        [[1.0, 2.0, 3.0], [2.0, 3.0, 3.0], [3.0, 3.0, 3.0]]
    """

    def __init__(
        self,
        n_steps: int,
        gamma: float,
        *,
        observation_keys: Sequence[NestedKey] = ("observation",),
        out_key: NestedKey = "n_step",
        restart_key: NestedKey = "env_restarted",
        path: bool = False,
    ) -> None:
        super().__init__()
        n_steps = check_int("n_steps", n_steps, 1)
        gamma = float(gamma)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if isinstance(observation_keys, str):
            observation_keys = (observation_keys,)
        if not observation_keys:
            raise ValueError("observation_keys must name at least one observation")
        if not isinstance(path, bool):
            raise TypeError(f"path must be a bool, got {path!r}")
        self.n_steps = n_steps
        self.gamma = gamma
        self.observation_keys = list(observation_keys)
        self.out_key = out_key
        self.restart_key = restart_key
        self.path = path

    def _out(self, key: NestedKey) -> NestedKey:
        return unravel_key((self.out_key, key))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the entries in place and returns ``tensordict``."""
        if tensordict.batch_dims < 1:
            raise ValueError("NStepReturns needs a batch with a time dimension [*B, T]")
        shape = tensordict.shape
        steps_t = shape[-1]
        flat = tensordict.reshape(-1, steps_t)  # [N, T]
        reward = flat.get(("next", "reward")).reshape(flat.shape)
        done = flat.get(("next", "done")).reshape(flat.shape).bool()
        terminated = flat.get(("next", "terminated")).reshape(flat.shape).bool()
        restart = flat.get(("next", self.restart_key), None)
        restart = torch.zeros_like(done) if restart is None else restart.reshape(flat.shape).bool()
        time = torch.arange(steps_t, device=reward.device)
        total = torch.zeros_like(reward)
        last = time.expand(flat.shape).clone()  # the last step in each window
        open_ = torch.ones_like(done)  # the window of t still extends
        for j in range(self.n_steps):
            at = (time + j).clamp(max=steps_t - 1)
            take = open_ & (time + j < steps_t)
            if j > 0:  # a restart at t itself is dropped from the buffer anyway
                take = take & ~restart[:, at]
            total = total + torch.where(take, reward[:, at] * self.gamma**j, 0.0)
            last = torch.where(take, time + j, last)
            open_ = take & ~done[:, at]
        rows = torch.arange(flat.shape[0], device=reward.device).unsqueeze(-1)
        # the window's steps t .. t+n-1, cut at its last step (later ones repeat it)
        offsets = torch.arange(self.n_steps, device=reward.device)
        window = torch.minimum(time[:, None] + offsets, last[..., None])
        for key in self.observation_keys:
            value = flat.get(unravel_key(("next", key)))
            tensordict.set(self._out(key), value[rows, last].reshape(*shape, *value.shape[2:]))
            if self.path:  # s_{t+1}, ..., s_{t+n}: [N, T, n, *obs]
                along = value[rows[..., None], window]
                tensordict.set(
                    self._out(("path", key)),
                    along.reshape(*shape, self.n_steps, *value.shape[2:]),
                )
        tensordict.set(self._out("reward"), total.reshape(*shape, 1))
        tensordict.set(self._out("terminated"), terminated[rows, last].reshape(*shape, 1))
        tensordict.set(self._out("steps"), (last - time + 1).reshape(*shape, 1))
        return tensordict
