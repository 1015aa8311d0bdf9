"""``SFKeys``: the one definition of the tensordict keys an SF policy reads and writes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from tensordict.utils import NestedKey

__all__ = ["SFKeys"]


@dataclass(frozen=True)
class SFKeys:
    """Tensordict keys of the successor-feature policy outputs.

    One instance is shared by :class:`~torchrl_sosf.modules.SFValueOperator` (which
    writes them), the exploration modules that follow it (which read ``psi`` and
    ``lambda_`` and rewrite the action entries) and
    :class:`~torchrl_sosf.modules.PixelReplayTransform` (which drops the recomputable
    ones before storage). Change them with ``SFValueOperator.set_keys(...)``.

    Attributes:
        phi (NestedKey): features ``phi`` [..., z]. Defaults to ``"phi"``.
        psi (NestedKey): successor features [..., A, z]. Defaults to ``"psi"``.
        lambda_ (NestedKey): packed second moments [..., A, z(z+1)/2] (``lambda`` is a
            Python keyword, hence the underscore). Defaults to ``"lambda"``.
        action_value (NestedKey): ``Q`` [..., A]. Defaults to ``"action_value"``.
        action (NestedKey): the greedy action. Defaults to ``"action"``.
        chosen_action_value (NestedKey): ``Q`` of that action [..., 1]. Defaults to
            ``"chosen_action_value"``.
        action_mask (NestedKey or None): boolean mask [..., A] of the allowed actions,
            as for TorchRL's ``QValueModule``; ``None`` (default) allows every action.
        task_id (NestedKey): the task of each sample (int64, batch shape), read by
            multi-task operators (``num_policies``) and
            :class:`~torchrl_sosf.modules.GPIPolicy`. Defaults to ``"task_id"``.

    Examples:
        >>> from torchrl_sosf.modules import SFKeys
        >>> keys = SFKeys(action_mask="mask")
        >>> keys.lambda_, keys.action_mask
        ('lambda', 'mask')
        >>> keys.recomputable()
        ('phi', 'psi', 'lambda', 'action_value', 'chosen_action_value')
        >>> keys.replace(psi=("agent", "psi")).psi
        ('agent', 'psi')
    """

    phi: NestedKey = "phi"
    psi: NestedKey = "psi"
    lambda_: NestedKey = "lambda"
    action_value: NestedKey = "action_value"
    action: NestedKey = "action"
    chosen_action_value: NestedKey = "chosen_action_value"
    action_mask: NestedKey | None = None
    task_id: NestedKey = "task_id"

    def replace(self, **changes) -> SFKeys:
        """A copy with ``changes`` (field names as above).

        An unknown name raises a ``ValueError`` listing the allowed ones.
        """
        allowed = tuple(f.name for f in dataclasses.fields(self))
        unknown = sorted(set(changes) - set(allowed))
        if unknown:
            raise ValueError(
                f"unknown SF key(s) {unknown}; the keys are {allowed} (e.g. psi='my_psi')"
            )
        return dataclasses.replace(self, **changes)

    def recomputable(self) -> tuple[NestedKey, ...]:
        """The outputs the loss recomputes from the observations (safe to drop from replay).

        The action is not among them: the loss reads the action taken.
        """
        return (self.phi, self.psi, self.lambda_, self.action_value, self.chosen_action_value)
