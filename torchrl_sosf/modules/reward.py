"""The second-order reward model ``r = phi^T o + beta phi^T A phi`` with ``A = L R^T``."""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torch import nn

from torchrl_sosf._validation import check_int, check_number, is_int
from torchrl_sosf.modules.packed import packed_trace, packed_trace_weights

__all__ = ["SecondOrderReward", "task_index"]


def task_index(
    task: torch.Tensor | int,
    num: int,
    *,
    key: NestedKey = "task",
    batch_shape: torch.Size | None = None,
    what: str = "reward rows (num_tasks)",
) -> torch.Tensor:
    """``task`` as an int64 index tensor of ``batch_shape``, checked to lie in ``[0, num)``.

    A trailing singleton dim (``[*batch, 1]``, TorchRL's usual layout of per-sample
    scalars) is dropped. A float or bool tensor, a wrong shape or an id out of range
    raises a ``ValueError`` that names ``key`` and the range.

    Examples:
        >>> task_index(torch.tensor([[0], [2]]), 3, key="task_id", batch_shape=(2,)).tolist()
        [0, 2]
        >>> task_index(torch.tensor([0.0, 1.0]), 3, key="task_id")
        Traceback (most recent call last):
        ...
        ValueError: task_id must be an integer (int64) tensor of task ids in [0, 3), got
        dtype torch.float32 (cast it with .long() if the ids are whole numbers)
        >>> task_index(torch.tensor([0, 3]), 3, key="task_id")
        Traceback (most recent call last):
        ...
        ValueError: task_id must hold task ids in [0, 3) (3 reward rows (num_tasks)), got ids
        in [0, 3]
    """
    if not isinstance(task, torch.Tensor):
        if not is_int(task):
            raise ValueError(
                f"{key} must be an int64 tensor (or an int) of task ids in [0, {num}), "
                f"got {type(task).__name__}"
            )
        task = torch.tensor(task)
    if task.dtype.is_floating_point or task.dtype.is_complex or task.dtype == torch.bool:
        raise ValueError(
            f"{key} must be an integer (int64) tensor of task ids in [0, {num}), got dtype "
            f"{task.dtype} (cast it with .long() if the ids are whole numbers)"
        )
    if batch_shape is not None:
        batch_shape = torch.Size(batch_shape)
        if task.shape == (*batch_shape, 1):
            task = task.squeeze(-1)
        if task.shape != batch_shape:
            raise ValueError(
                f"{key} must have the batch shape {tuple(batch_shape)} (or "
                f"{(*batch_shape, 1)}), got {tuple(task.shape)}"
            )
    task = task.long()
    if task.numel():
        low, high = int(task.min()), int(task.max())
        if low < 0 or high >= num:
            raise ValueError(
                f"{key} must hold task ids in [0, {num}) ({num} {what}), got ids in [{low}, {high}]"
            )
    return task


class SecondOrderReward(nn.Module):
    """Second-order reward head of the paper (Eq. 1, Appendix B), one row per task.

    ``r(phi) = phi^T o + beta * phi^T A phi`` with ``A = L R^T``, ``L, R`` of shape
    ``[z, f]``. ``beta = 0`` gives the linear successor-feature reward ``phi^T w``.

    With ``num_tasks=T`` the model holds one reward per task (the tasks of
    successor-feature transfer and GPI share the features ``phi``): ``o`` is
    ``[T, z]``, ``L`` and ``R`` are ``[T, z, f]``, and :meth:`forward` and
    :meth:`value` take ``task``, an int64 tensor of the batch shape (or with a
    trailing 1) that selects each sample's row. :meth:`add_tasks` appends rows for
    new tasks (transfer) with the paper's constant-plus-noise init.
    ``num_tasks=None`` (default) is the single-task model with today's shapes.

    Args:
        feature_dim (int): ``z``, the size of the features ``phi``.
        rank (int, optional): inner dimension ``f`` of the factorisation. ``None``
            (default) uses ``f = z``, so ``A = L R^T`` can be any ``z x z`` matrix.

    Keyword Args:
        num_tasks (int, optional): number of reward rows ``T``; ``None`` (default):
            one reward, without a task dim.
        init_scale (float): standard deviation of the normal initialisation of
            ``o``, ``L`` and ``R``. Defaults to ``0.1``.

    Examples:
        >>> import torch
        >>> reward = SecondOrderReward(feature_dim=4, rank=2)
        >>> phi = torch.randn(10, 4)
        >>> reward(phi).shape
        torch.Size([10])
        >>> reward.matrix().shape
        torch.Size([4, 4])
        >>> torch.allclose(reward(phi, beta=0.0), phi @ reward.o)
        True

        Several tasks: each sample reads its own row.

        >>> tasks = SecondOrderReward(4, num_tasks=3)
        >>> tasks.o.shape, tasks.L.shape
        (torch.Size([3, 4]), torch.Size([3, 4, 4]))
        >>> task = torch.tensor([0, 2, 2, 1, 0, 0, 1, 2, 1, 0])
        >>> r = tasks(phi, task=task)
        >>> r.shape, bool(torch.allclose(r[1], tasks(phi[1], task=torch.tensor(2))))
        (torch.Size([10]), True)
        >>> tasks(phi).shape  # no task: the reward of every row
        torch.Size([10, 3])
        >>> tasks.add_tasks(2, init_value=0.1).tolist()  # transfer: rows 3 and 4
        [3, 4]
        >>> tasks.num_tasks, bool((tasks.o[3:] == 0.1).all())
        (5, True)
    """

    def __init__(
        self,
        feature_dim: int,
        rank: int | None = None,
        *,
        num_tasks: int | None = None,
        init_scale: float = 0.1,
    ):
        super().__init__()
        feature_dim = check_int("feature_dim (z)", feature_dim, 1)
        rank = feature_dim if rank is None else check_int("rank (f)", rank, 1)
        if num_tasks is not None:
            num_tasks = check_int("num_tasks", num_tasks, 1)
        self.feature_dim = feature_dim
        self.rank = rank
        self.num_tasks = num_tasks
        lead = () if num_tasks is None else (num_tasks,)
        self.o = nn.Parameter(torch.randn(*lead, feature_dim) * init_scale)
        self.L = nn.Parameter(torch.randn(*lead, feature_dim, rank) * init_scale)
        self.R = nn.Parameter(torch.randn(*lead, feature_dim, rank) * init_scale)

    @property
    def multitask(self) -> bool:
        """``True`` when the reward has a task dim (``num_tasks`` is not ``None``)."""
        return self.num_tasks is not None

    def _task(self, task, batch_shape: torch.Size | None) -> torch.Tensor:
        if not self.multitask:
            raise ValueError(
                "task was given, but this SecondOrderReward has a single reward "
                "(num_tasks=None); build it with num_tasks=T for one row per task"
            )
        return task_index(task, self.num_tasks, batch_shape=batch_shape)

    def matrix(self) -> torch.Tensor:
        """``A = L R^T``: ``[z, z]``, or ``[T, z, z]`` with ``num_tasks=T``."""
        return self.L @ self.R.transpose(-1, -2)

    def forward(
        self, phi: torch.Tensor, beta: float = 1.0, task: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Predicted reward for features ``phi`` [..., z].

        Single task: shape ``[...]``. With ``num_tasks=T``: ``task`` (int64, of
        shape ``[...]`` or ``[..., 1]``) picks each sample's row, shape ``[...]``;
        without ``task`` the reward of every row, ``[..., T]``.
        """
        if not self.multitask:
            if task is not None:
                self._task(task, None)  # raises: a single reward takes no task
            linear = phi @ self.o
            if beta == 0:
                return linear
            # phi^T L R^T phi = (phi L) . (phi R): O(z f) instead of O(z^2)
            quadratic = ((phi @ self.L) * (phi @ self.R)).sum(-1)
            return linear + beta * quadratic
        if task is None:  # every row: [..., T]
            linear = phi @ self.o.T
            if beta == 0:
                return linear
            left = torch.einsum("...z,tzf->...tf", phi, self.L)
            right = torch.einsum("...z,tzf->...tf", phi, self.R)
            return linear + beta * (left * right).sum(-1)
        task = self._task(task, phi.shape[:-1])
        linear = (phi * self.o[task]).sum(-1)
        if beta == 0:
            return linear
        left = (phi.unsqueeze(-2) @ self.L[task]).squeeze(-2)
        right = (phi.unsqueeze(-2) @ self.R[task]).squeeze(-2)
        return linear + beta * (left * right).sum(-1)

    def value(
        self,
        psi: torch.Tensor,
        packed_lambda: torch.Tensor | None,
        beta: float = 1.0,
        task: torch.Tensor | None = None,
    ):
        """``Q = psi^T o + beta tr(A Lambda)`` from successor features (Eq. 2).

        Args:
            psi: successor features [..., z].
            packed_lambda: packed second moments [..., z(z+1)/2] or ``None`` when
                ``beta == 0``.
            beta: weight of the second-order term.
            task: with ``num_tasks=T``, the row of each sample, int64 of shape
                ``B`` where ``psi`` is ``[*B, ..., z]``: the row broadcasts over
                the dims after ``B`` (e.g. the policies and actions of
                ``psi [*B, P, A, z]``). Required for a multi-task reward.
        """
        if self.multitask:
            if task is None:
                raise ValueError(
                    f"task is required: this SecondOrderReward has num_tasks={self.num_tasks} "
                    "rows (pass an int64 tensor of the batch shape selecting each sample's row)"
                )
            task = task_index(task, self.num_tasks)
            extra = psi.dim() - 1 - task.dim()
            if extra < 0 or psi.shape[: task.dim()] != task.shape:
                raise ValueError(
                    f"task of shape {tuple(task.shape)} must match the leading dims of psi "
                    f"{tuple(psi.shape)}"
                )
            o = self.o[task].reshape(*task.shape, *(1,) * extra, self.feature_dim)
            value = (psi * o).sum(-1)
            if beta == 0:
                return value
            if packed_lambda is None:
                raise ValueError("packed_lambda is required when beta != 0")
            weights = packed_trace_weights(self.matrix())[task]
            weights = weights.reshape(*task.shape, *(1,) * extra, weights.shape[-1])
            return value + beta * (packed_lambda * weights).sum(-1)
        if task is not None:
            self._task(task, None)  # raises
        value = psi @ self.o
        if beta == 0:
            return value
        if packed_lambda is None:
            raise ValueError("packed_lambda is required when beta != 0")
        return value + beta * packed_trace(self.matrix(), packed_lambda)

    @torch.no_grad()
    def reset_constant_(self, value: float = 0.1) -> None:
        """Sets ``o``, ``L`` and ``R`` (every row) to a constant (transfer, Appendix E)."""
        self.o.fill_(value)
        self.L.fill_(value)
        self.R.fill_(value)

    @torch.no_grad()
    def reinitialise_(self, init_value: float = 0.1, init_noise: float = 0.0) -> None:
        """Sets ``o``, ``L`` and ``R`` (every row) to ``init_value`` plus
        ``N(0, init_noise^2)`` noise: the reward model of a transfer restarts from it
        (Appendix E's constant init when ``init_noise=0``; the noise breaks the
        ``L``/``R`` symmetry that keeps a constant ``A = L R^T`` rank one).

        Examples:
            >>> torch.manual_seed(0)
            <torch._C.Generator object at ...>
            >>> reward = SecondOrderReward(4, rank=2)
            >>> reward.reinitialise_(0.1)
            >>> bool((reward.o == 0.1).all()), torch.linalg.matrix_rank(reward.matrix()).item()
            (True, 1)
            >>> reward.reinitialise_(0.1, init_noise=0.1)
            >>> torch.linalg.matrix_rank(reward.matrix()).item()
            2
        """
        init_value = check_number("init_value", init_value)
        init_noise = check_number("init_noise", init_noise, minimum=0)
        self.reset_constant_(init_value)
        if init_noise:
            for p in self.parameters():
                p.add_(torch.randn_like(p) * init_noise)

    @torch.no_grad()
    def add_tasks(
        self, num_new: int, *, init_value: float = 0.1, init_noise: float = 0.0
    ) -> torch.Tensor:
        """Appends ``num_new`` reward rows for new tasks; returns their ids.

        The new rows of ``o``, ``L`` and ``R`` start at ``init_value`` plus
        ``N(0, init_noise^2)`` noise (the paper's constant init of transfer,
        Appendix E; the noise breaks the ``L``/``R`` symmetry). The existing rows
        keep their values. ``o``, ``L`` and ``R`` become new ``Parameter`` objects
        (their ``requires_grad`` is kept): build optimisers after the call.
        """
        if not self.multitask:
            raise ValueError(
                "add_tasks needs a multi-task reward: build SecondOrderReward(..., num_tasks=T)"
            )
        num_new = check_int("num_new", num_new, 1)
        init_value = check_number("init_value", init_value)
        init_noise = check_number("init_noise", init_noise, minimum=0)
        first = self.num_tasks
        for name in ("o", "L", "R"):
            old = getattr(self, name)
            new = torch.full(
                (num_new, *old.shape[1:]), init_value, dtype=old.dtype, device=old.device
            )
            if init_noise:
                new.add_(torch.randn_like(new) * init_noise)
            setattr(self, name, nn.Parameter(torch.cat([old.data, new]), old.requires_grad))
        self.num_tasks = first + num_new
        return torch.arange(first, self.num_tasks, device=self.o.device)

    def extra_repr(self) -> str:
        tasks = "" if self.num_tasks is None else f", num_tasks={self.num_tasks}"
        return f"feature_dim={self.feature_dim}, rank={self.rank}{tasks}"
