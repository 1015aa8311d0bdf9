"""Exact GPI on the Axes lattice: when can GPI over the 4 train-goal policies reach a test goal?

python benchmarks/gpi_exact.py docs/results/gpi

Tabular and exact (no learning): the lattice, goals, walls, rewards and episode length
of ``AxesEnv()`` (bounded arena). For each discount ``gamma``:

* ``pi_j`` = the optimal policy of train task ``j`` (value iteration, its episode ends at
  goal ``j``; ties: the first action, as ``GreedyQValueModule``);
* ``Q_j^t(s, a)`` = the value of ``pi_j`` under test reward ``t``, with goal ``j`` as
  ``loss.terminal`` treats it: ``stop`` (the recursion ends there) or ``absorbing``
  (goal ``j`` repeats forever: its reward counts ``1 / (1 - gamma)`` times);
* GPI acts on ``argmax_a max_j Q_j^t``; *no GPI* (``transfer.gpi=false``) on
  ``argmax_a Q_k^t`` for test goal ``4 + k``.

Both are rolled out in the real test episodes (they end at the test goal, or after
``max_steps``): from the 9 start cells of ``AxesEnv`` (the reward per step, the
goal-reached rate) and from every cell of the arena (goal reached). Writes exact.md.
"""

import itertools
import sys
from pathlib import Path

import numpy as np

from torchrl_sosf.envs import AxesEnv

env = AxesEnv(variant="hard")
step, T = env.step_size, env.max_steps
H = round(env.arena_half_width / step)
goals = np.rint(env.goal_positions.numpy() / step).astype(int)  # in lattice cells
cells = [(x, y) for x in range(-H, H + 1) for y in range(-H, H + 1)]
index = {c: i for i, c in enumerate(cells)}
N = len(cells)
moves = AxesEnv.ACTION_DISPLACEMENTS  # in lattice cells
nxt = np.array(
    [
        [index[(min(H, max(-H, x + dx)), min(H, max(-H, y + dy)))] for dx, dy in moves]
        for x, y in cells
    ]
)
pos = np.array(cells, float)
goal_cell = [index[tuple(g)] for g in goals]
reward = [-np.linalg.norm(pos - g, axis=1) * step for g in goals]  # of landing in each cell


def optimal_policy(j, gamma):
    term = np.zeros(N, bool)
    term[goal_cell[j]] = True
    v = np.zeros(N)
    for _ in range(1000):
        q = reward[j][nxt] + gamma * np.where(term[nxt], 0.0, v[nxt])
        v = q.max(1)
    return q.argmax(1)


def policy_q(pi, j, t, gamma, terminal):
    """Q^{pi_j}_{r_t} [N, A] with goal j terminal as ``terminal`` says."""
    term = np.zeros(N, bool)
    term[goal_cell[j]] = True
    landing = reward[t] / (1 - gamma) if terminal == "absorbing" else reward[t]
    v = np.zeros(N)
    for _ in range(3000):
        q = np.where(term[nxt], landing[nxt], reward[t][nxt] + gamma * v[nxt])
        v = q[np.arange(N), pi]
    return q


def rollout(action, t, starts):
    total, steps, reached = 0.0, 0, 0
    for c in starts:
        for _ in range(T):
            c = nxt[c, action[c]]
            total += reward[t][c]
            steps += 1
            if c == goal_cell[t]:
                reached += 1
                break
    return total / steps, reached / len(starts)


block = [index[c] for c in itertools.product((-1, 0, 1), repeat=2)]
every = [c for c in range(N) if c not in goal_cell]
lines = [
    "Exact GPI on the Axes lattice (`python benchmarks/gpi_exact.py`): the 4 test goals, "
    "optimal train policies, exact SFs and reward rows.",
    "",
    "| gamma | loss.terminal | GPI reward/step | GPI goal reached | GPI reached (every start) "
    "| no GPI reward/step | no GPI goal reached | no GPI reached (every start) |",
    "|---|---|---|---|---|---|---|---|",
]
GAMMAS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.99)
curves: dict = {}
for gamma in GAMMAS:
    pis = [optimal_policy(j, gamma) for j in range(4)]
    for terminal in ("stop", "absorbing"):
        row = []
        for kind in ("gpi", "nogpi"):
            res = []
            for t in range(4, 8):
                qs = np.stack([policy_q(pis[j], j, t, gamma, terminal) for j in range(4)])
                q = qs.max(0) if kind == "gpi" else qs[t - 4]
                act = q.argmax(1)
                res.append((*rollout(act, t, block), rollout(act, t, every)[1]))
            row += list(np.mean(res, 0))
        lines.append(f"| {gamma} | {terminal} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
        curves.setdefault(terminal, []).append((row[1], row[2]))
opt = [rollout(optimal_policy(t, 0.99), t, block) for t in range(4, 8)]
score, rate = np.mean(opt, 0)
lines += ["", f"Optimal test policy: {score:.2f} per step, goal reached {rate:.2f}."]
print("\n".join(lines))
if len(sys.argv) > 1:
    (Path(sys.argv[1]) / "exact.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (terminal, pts) in enumerate(curves.items()):
        ax.plot(GAMMAS, [p[0] for p in pts], "o-", color=f"C{i}", label=f"{terminal}, 9 starts")
        ax.plot(GAMMAS, [p[1] for p in pts], "s--", color=f"C{i}", label=f"{terminal}, every start")
    ax.set_xlabel("gamma")
    ax.set_ylabel("GPI goal reached (test goals)")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title("Exact GPI over the 4 train-goal policies (Axes lattice)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(sys.argv[1]) / "exact.png", dpi=110)
