"""How well the SF models' reward regression fits Reacher-hard's reward, with and without
the reconstruction loss (supervised, no RL).

The SF model learns ``r(s') = phi(s')^T o + beta phi^T A phi`` with ``phi = ReLU(W s' + b)``;
its encoder is trained on this regression plus, by default, the reconstruction
``|| s - g(phi(s)) ||^2``. This script fits exactly that (Adam 5e-4, batch 256, the loss terms
unweighted as in ``SecondOrderSFLoss``) on states drawn around the goals, in the learnable
setting's centred observation (hand, goal, mocap offset; ``observation_norm="centred"``), and
prints the reward's RMS error on fresh states: the reward of a greedy step changes by at most
3 cm (``action_repeat=3``), so an error of 2 cm leaves the greedy policy blind.

    python benchmarks/reacher_reward_fit.py            # z=8 second-order and z=24 linear
    python benchmarks/reacher_reward_fit.py --steps 18000
    python benchmarks/reacher_reward_fit.py --reward-weight 100  # the reward loss scaled up
"""

from __future__ import annotations

import os
import sys

import torch

# benchmarks/ is no package: _common is found there, also when this file is loaded by path
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import add_seed, make_parser  # noqa: E402

GOALS = torch.tensor([[-0.2, 0.45, 0.10], [0.2, 0.75, 0.10], [0.2, 0.45, 0.30], [-0.2, 0.75, 0.30]])
CENTRE = torch.tensor([0.0, 0.6, 0.2])


def states(n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Centred observations (hand, goal, mocap offset) and their rewards ``-||hand - goal||``."""
    box = torch.tensor([0.5, 0.4, 0.3])
    hand = CENTRE + (torch.rand(n, 3, generator=gen) - 0.5) * box
    goal = GOALS[torch.randint(len(GOALS), (n,), generator=gen)]
    offset = torch.randn(n, 3, generator=gen) * 0.01
    obs = torch.cat([(hand - CENTRE) / 0.2, (goal - CENTRE) / 0.2, offset / 0.05], -1)
    return obs, -(hand - goal).norm(dim=-1)


def fit(
    z: int, beta: float, reconstruction: bool, steps: int, seed: int, reward_weight: float = 1.0
) -> float:
    """RMS error of the fitted reward on 20,000 fresh states."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    encoder = torch.nn.Sequential(torch.nn.Linear(9, z), torch.nn.ReLU())
    decoder = torch.nn.Linear(z, 9)
    o = torch.nn.Parameter(torch.zeros(z))
    L = torch.nn.Parameter(torch.randn(z, z) * 0.1)
    R = torch.nn.Parameter(torch.randn(z, z) * 0.1)
    params = [*encoder.parameters(), *decoder.parameters(), o, L, R]
    optim = torch.optim.Adam(params, lr=5e-4)

    def predict(phi):
        return phi @ o + beta * ((phi @ (L @ R.T)) * phi).sum(-1)

    for _ in range(steps):
        obs, reward = states(256, gen)
        phi = encoder(obs)
        loss = reward_weight * ((predict(phi) - reward) ** 2).mean()
        if reconstruction:
            loss = loss + ((decoder(phi) - obs) ** 2).sum(-1).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
    obs, reward = states(20_000, gen)
    with torch.no_grad():
        return ((predict(encoder(obs)) - reward) ** 2).mean().sqrt().item()


def main(argv=None):
    p = make_parser(__doc__)
    p.add_argument("--steps", type=int, default=6000)
    add_seed(p, 0)
    p.add_argument(
        "--reward-weight", type=float, default=1.0, help="weight of the reward loss (SF loss: 1)"
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print("| model | reconstruction | reward RMS error (m) |\n|---|---|---:|")
    for name, z, beta in (("Second-Order SF", 8, 1.0), ("Linear SF", 24, 0.0)):
        for rec in (True, False):
            err = fit(z, beta, rec, args.steps, args.seed, args.reward_weight)
            print(f"| {name} (z = {z}) | {'on' if rec else 'off'} | {err:.4f} |", flush=True)


if __name__ == "__main__":
    main()
