"""``Updater(compile=True)`` (``optim.compile``): the same updates as eager, to rounding."""

from __future__ import annotations

import pytest
import torch

from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.config import TrainConfig, validate
from torchrl_sosf.experiments.update import Updater


def _updater(cfg: TrainConfig, compile: bool):
    torch.manual_seed(0)
    env = builders.make_env(cfg.env, num_envs=8, seed=0)
    model = builders.make_model(cfg, env)
    loss = builders.make_loss(cfg, model)
    update = Updater(
        loss,
        builders.make_optimizers(cfg, loss, cfg.optim.lr),
        max_grad_norm=cfg.optim.max_grad_norm,
        target_updater=builders.make_target_updater(cfg, loss),
        compile=compile,
    )
    batch = env.rollout(16, model, break_when_any_done=False).reshape(-1)
    return update, model, batch.exclude(*[k for k in model.out_keys if k != "action"])


def test_compile_is_off_by_default_and_validated():
    assert TrainConfig().optim.compile is False
    cfg = TrainConfig()
    cfg.optim.compile = "yes"
    with pytest.raises(ValueError, match="optim.compile"):
        validate(cfg)


@pytest.mark.slow  # torch.compile of the loss: one to three minutes on 2 shared cores
def test_compiled_updates_match_eager_to_rounding():
    cfg = TrainConfig()
    eager, eager_model, batch = _updater(cfg, compile=False)
    compiled, compiled_model, same_batch = _updater(cfg, compile=True)
    assert compiled.compiled and not eager.compiled
    assert (batch == same_batch).all()
    moved = [p.clone() for p in eager_model.parameters()]
    for step in range(3):
        a = eager(batch.clone(), step=step, diagnostics=step == 2)
        b = compiled(batch.clone(), step=step, diagnostics=step == 2)
        for key in ("loss_psi", "loss_lambda", "loss_reward", "loss_reconstruction"):
            torch.testing.assert_close(b[key], a[key], rtol=1e-4, atol=1e-6)
    for p, q in zip(eager_model.parameters(), compiled_model.parameters()):
        torch.testing.assert_close(q, p, rtol=1e-4, atol=1e-6)
    assert any(not torch.equal(p, q) for p, q in zip(moved, eager_model.parameters()))
