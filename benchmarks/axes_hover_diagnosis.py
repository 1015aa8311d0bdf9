"""Why does the single-head z = 8 Second-Order SF hover in the Axes-easy start block?

Trains one model (``torchrl_sosf.experiments.run``, the defaults plus the dotted
overrides given on the command line), then, on the trained checkpoint:

* greedy trajectories from every start cell and goal: goal-reached rate, steps, the
  largest ``|coordinate|`` reached (in steps), how often a move hits the wall;
* Q per action at the start cells (the model) against the *true* Q of the learned
  greedy policy: take ``a``, then follow the greedy policy, discounted with the loss's
  gamma, until the goal (the time limit is not observed, so the TD fixed point ignores
  it: a 600-step horizon, gamma^600 = 0.0024), and the same with the 25-step limit (what an episode pays);
* the action the model prefers at each start cell vs. the optimal action;
* over the whole 17 x 17 arena, by region (start block, 1-2 steps from the goal, all
  cells): the reward model's error ``|r_hat(s) - r(s)|``, how often the greedy action
  is optimal, the spread of Q over the actions and ``max_a Q``.

* a probe of what the features carry (``probe``): the optimal ``Q*(s, a)`` of every
  (arena cell, goal) by value iteration on the lattice (walls, termination at the goal,
  the loss's gamma), and a small MLP (2 hidden layers as wide as the psi heads, and
  of 32) fitted, on all 17 x 17 x 4 (cell, goal) states, from the trained ``phi(s)``, from the
  raw observation and from the ``phi`` of an untrained encoder, to the optimal action
  and to the advantage ``Q* - max Q*``: if ``phi`` does not give the optimal action, no
  psi / Lambda head that reads ``phi`` alone can.

``--try`` changes the loss for the training run (a monkeypatch of
``SecondOrderSFLoss`` in this process only; the library is unchanged):
``reward_detached`` regresses the reward on ``phi(s').detach()`` (the encoder is then
trained by the reconstruction loss alone); ``td_to_encoder`` lets the psi / Lambda TD
losses' gradient reach the encoder (the library detaches ``phi`` there).

    OMP_NUM_THREADS=1 python benchmarks/axes_hover_diagnosis.py --out /tmp/h0 \\
        env.variant=easy seed=0 collector.total_frames=300000

Prints one JSON line of the figures (also written to ``<out>/diagnosis.json``).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from torchrl_sosf.envs import AxesEnv
from torchrl_sosf.experiments import builders
from torchrl_sosf.experiments.checkpoint import load_checkpoint
from torchrl_sosf.experiments.config import TrainConfig
from torchrl_sosf.experiments.loop import run
from torchrl_sosf.modules import SFValueOperator
from torchrl_sosf.objectives import SecondOrderSFLoss

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import make_parser  # noqa: E402

START = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)]


def _config(out: Path, overrides: list[str]) -> TrainConfig:
    cfg = OmegaConf.structured(TrainConfig)
    cfg.env.variant = "easy"
    cfg.logger.backend = "none"
    cfg.progress = False
    cfg.output_dir = str(out)
    cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(overrides))
    return OmegaConf.to_object(cfg)


def _state(env: AxesEnv, cells: torch.Tensor, goal):
    td = env.reset(goal_id=goal)
    td["position"] = cells.to(torch.float32) * env.step_size
    td["observation"] = env._observation(td["position"], td["goal_id"])[0]
    return td


@torch.no_grad()
def _greedy_return(model, env: AxesEnv, cells, goal, first_action, gamma, horizon):
    """Discounted return of ``first_action`` then the greedy policy, ``horizon`` steps."""
    td = _state(env, cells, goal)
    total = torch.zeros(len(cells))
    alive = torch.ones(len(cells), dtype=torch.bool)
    for t in range(horizon):
        if t == 0:
            action = torch.nn.functional.one_hot(first_action, 4).to(torch.int64)
        else:
            action = model(td.clone())["action"]
        td["action"] = action
        td = env.step(td)
        r = td["next", "reward"].squeeze(-1)
        total += torch.where(alive, gamma**t * r, 0.0)
        alive &= ~td["next", "terminated"].squeeze(-1)
        td = env.step_mdp(td)
        td["elapsed_steps"].zero_()  # no time limit
        if not alive.any():
            break
    return total


@torch.no_grad()
def diagnose(cfg: TrainConfig, checkpoint: Path, horizon: int = 600) -> dict:
    env = builders.make_env(cfg.env, num_envs=len(START), seed=0)
    # one batch for every (goal, first action, start cell) of the true-Q rollouts
    qenv = builders.make_env(cfg.env, num_envs=4 * 4 * len(START), seed=0)
    model = builders.make_model(cfg, env)
    model.load_state_dict(load_checkpoint(checkpoint)["model"])
    gamma = cfg.loss.gamma
    cells = torch.tensor(START)
    goals = env.train_goal_ids if cfg.env.goals == "train" else env.test_goal_ids
    out: dict = {"per_goal": {}}
    reached, steps, max_coord, wall, q_err, q_model, q_true, q_ep, agree = ([] for _ in range(9))
    # true Q: [goal, action, cell], one batched rollout each
    n_g = len(goals)
    all_cells = cells.repeat(n_g * 4, 1)
    all_goals = goals.repeat_interleave(4 * len(START))
    all_first = torch.arange(4).repeat_interleave(len(START)).repeat(n_g)

    def by_goal(values):
        v = values.reshape(n_g, 4, len(START)).transpose(1, 2)  # [goal, cell, action]
        return {g: v[i] for i, g in enumerate(goals.tolist())}

    q_args = (model, qenv, all_cells, all_goals, all_first, gamma)
    true_q = by_goal(_greedy_return(*q_args, horizon))
    true_q_episode = by_goal(_greedy_return(*q_args, env.max_steps))
    for g in goals.tolist():
        # greedy trajectories, 25 steps
        td = _state(env, cells, g)
        alive = torch.ones(len(START), dtype=torch.bool)
        n = torch.zeros(len(START))
        far = td["position"].abs().amax(-1) / env.step_size
        hits = 0
        goal_hit = torch.zeros(len(START), dtype=torch.bool)
        for _ in range(env.max_steps):
            td["action"] = model(td.clone())["action"]
            intended = td["position"] + td["action"].float() @ env.action_displacements
            td = env.step(td)
            moved = td["next", "position"]
            hits += int(((intended - moved).abs().amax(-1) > 1e-4)[alive].sum())
            far = torch.where(alive, torch.maximum(far, moved.abs().amax(-1) / env.step_size), far)
            n += alive.float()
            goal_hit |= alive & td["next", "terminated"].squeeze(-1)
            alive &= ~td["next", "done"].squeeze(-1)
            td = env.step_mdp(td)
            if not alive.any():
                break
        reached += goal_hit.float().tolist()
        steps += n.tolist()
        max_coord += far.tolist()
        wall.append(hits / n.sum().item())
        # Q per action at the start cells vs the true Q of the greedy policy
        qm = model(_state(env, cells, g))["action_value"]  # [9, 4]
        qt, qe = true_q[g], true_q_episode[g]
        best = env.optimal_action(_state(env, cells, g)).long().argmax(-1)
        agree += (qm.argmax(-1) == best).float().tolist()
        q_err += (qm - qt).abs().mean(-1).tolist()
        q_model += qm.mean(-1).tolist()
        q_true += qt.mean(-1).tolist()
        q_ep += qe.mean(-1).tolist()
        out["per_goal"][g] = {
            "goal_reached": goal_hit.float().mean().item(),
            "model_q_origin": [round(v, 2) for v in qm[4].tolist()],
            "true_q_origin": [round(v, 2) for v in qt[4].tolist()],
            "greedy_action_origin": AxesEnv.ACTIONS[int(qm[4].argmax())],
            "optimal_action_origin": AxesEnv.ACTIONS[int(best[4])],
        }
    out["by_region"] = _regions(cfg, model)
    m = statistics.fmean
    out.update(
        goal_reached=m(reached),
        mean_steps=m(steps),
        mean_max_coord_steps=m(max_coord),
        wall_hit_rate=m(wall),
        optimal_action_agreement=m(agree),
        mean_model_q=m(q_model),
        mean_true_q_no_limit=m(q_true),
        mean_true_q_25_steps=m(q_ep),
        mean_abs_q_error_vs_true=m(q_err),
    )
    return out


@torch.no_grad()
def _regions(cfg: TrainConfig, model, w: int = 8) -> dict:
    axis = torch.arange(-w, w + 1)
    cells = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    env = builders.make_env(cfg.env, num_envs=len(cells), seed=0)
    goals = env.train_goal_ids if cfg.env.goals == "train" else env.test_goal_ids
    acc: dict = {}
    for g in goals.tolist():
        td = _state(env, cells, g)
        true_r = -(td["position"] - env.goal_positions[g]).norm(dim=-1)
        pred_r = model.reward(model.features(td["observation"]), cfg.model.beta)
        q = model(td.clone())["action_value"]
        opt = env.optimal_action(td).long().argmax(-1)
        manhattan = (cells - (env.goal_positions[g] / env.step_size).round()).abs().sum(-1)
        regions = {
            "start_block": cells.abs().amax(-1) <= 1,
            "1-2_steps_from_goal": (manhattan > 0) & (manhattan <= 2),
            "all_cells": manhattan >= 0,
        }
        for name, m in regions.items():
            row = acc.setdefault(name, {k: [] for k in ("reward_err", "greedy_opt", "spread", "q")})
            row["reward_err"].append((pred_r - true_r)[m].abs().mean().item())
            row["greedy_opt"].append((q.argmax(-1) == opt)[m].float().mean().item())
            row["spread"].append((q.amax(-1) - q.amin(-1))[m].mean().item())
            row["q"].append(q.amax(-1)[m].mean().item())
    return {
        name: {k: round(statistics.fmean(v), 4) for k, v in row.items()}
        for name, row in acc.items()
    }


TRIES = ("none", "reward_detached", "td_to_encoder")


def _patch_loss(kind: str) -> None:
    """``--try``: change how the loss routes gradients into the encoder (this process)."""
    if kind == "reward_detached":
        reward_loss = SecondOrderSFLoss._reward_loss

        def detached_reward(self, phi_next, batch, tensordict):
            return reward_loss(self, phi_next.detach(), batch, tensordict)

        SecondOrderSFLoss._reward_loss = detached_reward  # type: ignore[method-assign]
    elif kind == "td_to_encoder":
        online, psi_loss, lambda_loss = (
            SecondOrderSFLoss._online_features,
            SecondOrderSFLoss._psi_loss,
            SecondOrderSFLoss._lambda_loss,
        )

        def keep_phi(self, batch):
            phi, phi_next = online(self, batch)
            self._attached_phi = phi  # forward passes phi.detach() on; use this instead
            return phi, phi_next

        def psi_attached(self, phi, batch, targets, tensordict):
            return psi_loss(self, self._attached_phi, batch, targets, tensordict)

        def lambda_attached(self, phi, batch, targets, tensordict):
            return lambda_loss(self, self._attached_phi, batch, targets, tensordict)

        # the operator detaches phi as well (SFValueOperator.successor_features /
        # second_moments); here the heads read phi as it is
        def psi_heads(op, phi):
            return op.reshape_head(op.psi_head(phi), "psi_head", phi.shape[:-1])

        def lambda_heads(op, phi):
            return op.reshape_head(op.lambda_head(phi), "lambda_head", phi.shape[:-1])

        SecondOrderSFLoss._online_features = keep_phi  # type: ignore[method-assign]
        SecondOrderSFLoss._psi_loss = psi_attached  # type: ignore[method-assign]
        SecondOrderSFLoss._lambda_loss = lambda_attached  # type: ignore[method-assign]
        SFValueOperator.successor_features = psi_heads  # type: ignore[method-assign]
        SFValueOperator.second_moments = lambda_heads  # type: ignore[method-assign]
    elif kind != "none":
        raise ValueError(f"--try must be one of {TRIES}, got {kind!r}")


def _optimal_q(env: AxesEnv, cells: torch.Tensor, goal: int, gamma: float) -> torch.Tensor:
    """``Q*(cell, a)`` [cells, 4] by value iteration on the arena's lattice (walls,
    the episode ends at the goal: its reward is paid, nothing after)."""
    w = int(round(env.arena_half_width / env.step_size))
    disp = torch.tensor(AxesEnv.ACTION_DISPLACEMENTS)
    nxt = (cells[:, None, :] + disp[None]).clamp(-w, w)  # [cells, 4, 2]
    index = {tuple(c): i for i, c in enumerate(cells.tolist())}
    nxt_i = torch.tensor([[index[tuple(c)] for c in row] for row in nxt.tolist()])
    goal_cell = (env.goal_positions[goal] / env.step_size).round()
    reward = -(nxt.float() * env.step_size - env.goal_positions[goal]).norm(dim=-1)
    at_goal = (nxt.float() == goal_cell).all(-1)
    v = torch.zeros(len(cells))
    for _ in range(3000):
        q = reward + gamma * torch.where(at_goal, 0.0, v[nxt_i])
        v_new = q.amax(-1)
        if (v_new - v).abs().max() < 1e-6:
            break
        v = v_new
    return q


def _fit_probe(x: torch.Tensor, q: torch.Tensor, width: int, steps: int = 2000) -> dict:
    """An MLP x -> 4 (2 hidden layers of ``width``), fitted twice: as a classifier of the
    optimal action (cross-entropy on the tied optimal actions) and as a regression of
    the advantage ``Q*(s, a) - max_a Q*(s, a)``. Returns the classifier's accuracy
    (a pick among the tied optimal actions counts) and the regression's R^2 and its
    argmax's accuracy."""
    x = (x - x.mean(0)) / (x.std(0) + 1e-6)
    best = q.amax(-1, keepdim=True)
    optimal = (q >= best - 1e-4).float()
    advantage = q - best

    def fit(loss_fn):
        torch.manual_seed(0)
        net = torch.nn.Sequential(
            torch.nn.Linear(x.shape[-1], width),
            torch.nn.ReLU(),
            torch.nn.Linear(width, width),
            torch.nn.ReLU(),
            torch.nn.Linear(width, 4),
        )
        opt = torch.optim.Adam(net.parameters(), lr=3e-3)
        for _ in range(steps):
            opt.zero_grad()
            loss_fn(net(x)).backward()
            opt.step()
        with torch.no_grad():
            out = net(x)
        return out, optimal.gather(-1, out.argmax(-1, keepdim=True)).mean().item()

    target = optimal / optimal.sum(-1, keepdim=True)
    _, acc = fit(lambda o: -(target * o.log_softmax(-1)).sum(-1).mean())
    scale = advantage.std()
    pred, acc_q = fit(lambda o: ((o - advantage) / scale).pow(2).mean())
    r2 = 1 - (pred - advantage).pow(2).sum() / (advantage - advantage.mean()).pow(2).sum()
    return {
        "optimal_action_classifier": round(acc, 3),
        "advantage_r2": round(r2.item(), 3),
        "optimal_action_from_advantage": round(acc_q, 3),
    }


@torch.no_grad()
def probe(cfg: TrainConfig, checkpoint: Path, w: int = 8) -> dict:
    """What the features carry: probes fitted from phi / the observation to Q*."""
    axis = torch.arange(-w, w + 1)
    cells = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    env = builders.make_env(cfg.env, num_envs=len(cells), seed=0)
    model = builders.make_model(cfg, env)
    model.load_state_dict(load_checkpoint(checkpoint)["model"])
    untrained = []
    for seed in range(3):  # a random ReLU projection keeps more or less, by its seed
        torch.manual_seed(seed)
        untrained.append(builders.make_model(cfg, env))
    goals = env.train_goal_ids if cfg.env.goals == "train" else env.test_goal_ids
    obs, phi, qs = [], [], []
    phi0: list[list[torch.Tensor]] = [[] for _ in untrained]
    for g in goals.tolist():
        td = _state(env, cells, g)
        obs.append(td["observation"])
        phi.append(model.features(td["observation"]))
        for i, m in enumerate(untrained):
            phi0[i].append(m.features(td["observation"]))
        qs.append(_optimal_q(env, cells, g, cfg.loss.gamma))
    q = torch.cat(qs)
    head = cfg.model.z_factor * cfg.model.feature_dim  # the psi / Lambda hidden width
    with torch.enable_grad():
        return {
            "head_width": head,
            "phi_trained": _fit_probe(torch.cat(phi), q, head),
            "observation": _fit_probe(torch.cat(obs), q, head),
            "phi_untrained_seeds_0_1_2": [_fit_probe(torch.cat(f), q, head) for f in phi0],
            "phi_trained_width32": _fit_probe(torch.cat(phi), q, 32),
            "phi_dead_units": int((torch.cat(phi).std(0) < 1e-6).sum()),
        }


def main() -> None:
    parser = make_parser(__doc__)
    parser.add_argument("--out", required=True)
    parser.add_argument("--skip-train", action="store_true", help="diagnose <out> as it is")
    parser.add_argument("--try", dest="try_", default="none", choices=TRIES)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    cfg = _config(out, args.overrides)
    _patch_loss(args.try_)
    if not args.skip_train:
        result = run(cfg)
        train = {
            "score": result.score,
            "goal_reached_train": result.goal_reached,
            "eval_score": result.eval_score,
            "eval_goal_reached": result.eval_goal_reached,
        }
    else:
        train = json.loads((out / "summary.json").read_text())
    report = {
        "try": args.try_,
        "overrides": args.overrides,
        "train": train,
        **diagnose(cfg, out / "checkpoint.pt"),
        "probe": probe(cfg, out / "checkpoint.pt"),
    }
    (out / "diagnosis.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: v for k, v in report.items() if k not in ("per_goal", "by_region")}))
    for name, row in report["by_region"].items():
        print(name, json.dumps(row))
    for g, v in report["per_goal"].items():
        print(g, json.dumps(v))


if __name__ == "__main__":
    main()
