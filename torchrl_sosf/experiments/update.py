"""One gradient update of the training loop, as a callable built once.

:class:`Updater` holds what every update needs (the loss, its optimisers, the per-group
gradient clipping, the target updater) so that the loop reads
``out = update(buffer.sample(), step=updates)``, as TorchRL's sota scripts do. Problems
are raised as :class:`NonFiniteUpdate`; the loop decides whether to stop or skip.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_sosf._compat import target_update

__all__ = ["Updater", "NonFiniteUpdate"]


class NonFiniteUpdate(FloatingPointError):
    """An update met a NaN/inf: ``what`` names it; ``fatal`` if the parameters are already
    bad (skipping the batch cannot undo it).

    Examples:
        >>> err = NonFiniteUpdate("non-finite loss: loss_psi (nan)")
        >>> err.what, err.fatal
        ('non-finite loss: loss_psi (nan)', False)
    """

    def __init__(self, what: str, fatal: bool = False) -> None:
        super().__init__(what)
        self.what, self.fatal = what, fatal


class Updater:
    """``update(batch, step=k)``: loss, backward, clipping, optimiser step, target update.

    With several optimisers (the paper's alternating scheme) update ``k`` uses the
    ``k % len(optimizers)``-th one and the sum of its group's losses
    (``loss.GROUP_LOSSES``); with one (``"all"``) the sum of every ``loss_*`` entry.
    Gradients are clipped per parameter group (``max_grad_norm``; with one global norm
    the large TD gradients would shrink the reward model's steps).

    Raises :class:`NonFiniteUpdate` for a non-finite loss (nothing was changed), a
    non-finite gradient (the gradients are cleared, nothing stepped) or parameters that
    became non-finite after the step (``fatal``).

    Args:
        loss: a :class:`~torchrl_sosf.objectives.SecondOrderSFLoss`.
        optimizers: ``{group name or "all": optimiser}``, as from ``builders.make_optimizers``.
        max_grad_norm: clip each group's gradient norm to this (``None``: no clipping).
        target_updater: stepped after each applied update (``None``: no target network).
        param_names: ``{id(param): name}`` for readable error messages.
        compile: call the loss through ``torch.compile(loss)``. Faster per update once
            compiled (the SF loss's forward and backward: about 1.6x on CPU), but the
            first updates take minutes to compile and the fused kernels round
            differently, so a run is no longer bit for bit the eager one. Defaults to
            ``False``.

    Examples:
        >>> from torchrl_sosf.experiments import builders
        >>> from torchrl_sosf.experiments.config import TrainConfig
        >>> cfg = TrainConfig()
        >>> env = builders.make_env(cfg.env, num_envs=4, seed=0)
        >>> model = builders.make_model(cfg, env)
        >>> loss = builders.make_loss(cfg, model)
        >>> update = Updater(loss, builders.make_optimizers(cfg, loss, 1e-3), max_grad_norm=10.0)
        >>> batch = env.rollout(8, model, break_when_any_done=False).reshape(-1)
        >>> out = update(batch, step=0)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_lambda', 'loss_psi', 'loss_reconstruction', 'loss_reward']
    """

    def __init__(
        self,
        loss,
        optimizers: dict[str, torch.optim.Optimizer],
        *,
        max_grad_norm: float | None = None,
        target_updater=None,
        param_names: dict[int, str] | None = None,
        compile: bool = False,
    ) -> None:
        self.loss = loss
        self.compiled = compile
        self._forward = torch.compile(loss) if compile else loss
        self.optimizers = optimizers
        self.max_grad_norm = max_grad_norm
        self.target_updater = target_updater
        self.names = list(optimizers)
        self.group_losses = {name: loss.GROUP_LOSSES.get(name) for name in optimizers}
        groups = loss.parameter_groups()
        self.clip_groups = {
            name: list(groups.values()) if name == "all" else [groups[name]] for name in optimizers
        }
        self.optim_params = {
            name: [p for g in o.param_groups for p in g["params"]] for name, o in optimizers.items()
        }
        if param_names is None:
            param_names = {id(p): n for n, p in loss.named_parameters()}
        self.param_names = param_names

    def __call__(self, batch: TensorDictBase, *, step: int, diagnostics: bool = False):
        """Applies update number ``step`` on ``batch``; returns the loss output."""
        self.loss.diagnostics = diagnostics
        out = self._forward(batch)
        losses = [k for k in out.keys() if k.startswith("loss_")]
        # one check for all the losses; the names only when one failed
        if not torch.isfinite(torch.cat([out[k].reshape(-1) for k in losses])).all():
            bad = [f"{k} ({out[k].item()})" for k in losses if not torch.isfinite(out[k]).all()]
            raise NonFiniteUpdate(f"non-finite loss: {', '.join(bad)}")
        name = self.names[step % len(self.names)]
        keys = self.group_losses[name] or losses
        total = sum(out[k] for k in keys if k in out.keys())
        optim = self.optimizers[name]
        optim.zero_grad(set_to_none=True)
        total.backward()
        norm = torch.stack([self._clip(params) for params in self.clip_groups[name]]).sum()
        if not torch.isfinite(norm):
            optim.zero_grad(set_to_none=True)
            raise NonFiniteUpdate(f"non-finite gradient (norm {norm.item()}) of {' + '.join(keys)}")
        optim.step()
        params = self.optim_params[name]
        if not torch.isfinite(torch.nn.utils.get_total_norm(params)):
            names = [
                self.param_names.get(id(p), "?") for p in params if not torch.isfinite(p).all()
            ]
            raise NonFiniteUpdate(
                f"parameters {names} became non-finite after the step on {' + '.join(keys)}",
                fatal=True,
            )
        if self.target_updater is not None:
            target_update(self.target_updater)
        return out

    def _clip(self, params) -> torch.Tensor:
        if self.max_grad_norm is not None:
            return torch.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
        return torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
