"""Exploration with the learned second moments ``Lambda`` (Section 4.6 and beyond).

Two TorchRL exploration modules that go after an
:class:`~torchrl_sosf.modules.SFValueOperator` in a ``TensorDictSequential``, with
the contract of TorchRL's ``EGreedyModule``: they act when the exploration type
is ``RANDOM`` or unset, pass the tensordict through untouched under
``DETERMINISTIC`` (and ``MODE``/``MEAN``), anneal their strength with
``step(frames)``, and keep that strength in a registered buffer so that collector
weight synchronisation carries it to worker processes.

* :class:`LambdaNoiseExploration` (the paper): ``Lambda_hat = Lambda + eps * Lambda``
  with ``eps`` drawn from a distribution of scale ``alpha``; the action is the argmax
  of ``psi^T o + beta tr(A Lambda_hat)``.
* :class:`VarianceBonusExploration` (beyond the paper): an optimism bonus from the
  feature covariance ``(1 - gamma) Lambda - (1 - gamma)^2 psi psi^T`` under the
  discounted state occupancy, see :func:`occupancy_covariance` and
  ``docs/exploration.md`` for the derivation and its assumptions.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_sosf._validation import check_int, check_number
from torchrl_sosf.modules.gpi import GPIPolicy
from torchrl_sosf.modules.packed import unpack_symmetric
from torchrl_sosf.modules.value_operator import SFValueOperator

__all__ = [
    "LambdaNoiseExploration",
    "VarianceBonusExploration",
    "occupancy_covariance",
    "LAMBDA_NOISES",
]

LAMBDA_NOISES = ("uniform", "gaussian", "per_entry")


def occupancy_covariance(
    psi: torch.Tensor, packed_lambda: torch.Tensor, gamma: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and covariance of ``phi`` under the normalised discounted occupancy.

    With ``psi = E[sum_t gamma^t phi_t]`` and ``Lambda = E[sum_t gamma^t phi_t phi_t^T]``
    and the occupancy ``d(s') = (1 - gamma) sum_t gamma^t P(s_t = s')`` (a probability
    distribution when the episode never ends, or is bootstrapped through time limits)::

        mean = (1 - gamma) psi
        cov  = (1 - gamma) Lambda - (1 - gamma)^2 psi psi^T   (= E_d[phi phi^T] - mean mean^T)

    ``cov`` mixes the spread of the features *along* the expected path with the
    spread caused by randomness; it is not the variance of the return (that needs
    the cross-time terms ``phi_t phi_u^T``, which ``Lambda`` does not hold).

    Args:
        psi: successor features [..., z].
        packed_lambda: packed second moments [..., z(z+1)/2].
        gamma: discount in ``[0, 1)`` used to learn ``psi`` and ``Lambda``.

    Returns:
        ``(mean [..., z], cov [..., z, z])``.

    Examples:
        >>> import torch
        >>> from torchrl_sosf.modules.packed import pack_symmetric
        >>> phi = torch.tensor([[1.0, 0.0], [0.0, 1.0]])  # two states, half the mass each
        >>> gamma = 0.5  # psi and Lambda of an occupancy that is 50/50 on the two states
        >>> psi = phi.mean(0) / (1 - gamma)
        >>> lam = (phi[:, :, None] * phi[:, None, :]).mean(0) / (1 - gamma)
        >>> mean, cov = occupancy_covariance(psi, pack_symmetric(lam), gamma)
        >>> mean.tolist(), cov.tolist()
        ([0.5, 0.5], [[0.25, -0.25], [-0.25, 0.25]])
    """
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
    mass = 1.0 - gamma
    mean = mass * psi
    cov = mass * unpack_symmetric(packed_lambda) - mean.unsqueeze(-1) * mean.unsqueeze(-2)
    return mean, cov


class _AnnealedSFExploration(TensorDictModuleBase):
    """Shared machinery: the annealed buffer, the exploration-type switch, the argmax.

    Subclasses set ``annealed_name`` and implement ``explore_values(psi, lambda)``,
    which returns the exploratory action values and any extra entries to write.
    """

    annealed_name = "alpha"

    def __init__(
        self,
        operator: SFValueOperator | GPIPolicy,
        init: float,
        end: float,
        annealing_num_steps: int,
        *,
        psi_key: NestedKey | None = None,
        lambda_key: NestedKey | None = None,
        action_key: NestedKey | None = None,
        action_value_key: NestedKey | None = None,
        chosen_action_value_key: NestedKey | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(operator, (SFValueOperator, GPIPolicy)):
            raise TypeError(
                f"operator must be an SFValueOperator or a GPIPolicy, got {type(operator).__name__}"
            )
        if operator.beta == 0 or operator.lambda_head is None:
            raise ValueError(
                f"{type(self).__name__} needs Lambda: the operator must have beta != 0 "
                f"and a lambda_head (got beta={operator.beta})"
            )
        name = self.annealed_name
        init = check_number(f"{name}_init", init, minimum=0)
        end = check_number(f"{name}_end", end, minimum=0)
        if end > init:
            raise ValueError(
                f"{name}_end must be <= {name}_init (the strength only decays), got "
                f"{name}_init={init}, {name}_end={end}"
            )
        annealing_num_steps = check_int("annealing_num_steps", annealing_num_steps, 1)
        # A plain attribute, not a submodule: the reward and heads belong to the
        # operator (registering them twice would duplicate them in state_dict and
        # in the collector's weight sync). Pickling/deep-copying the policy keeps
        # the reference pointing at the copy's own operator.
        self.__dict__["_operator"] = operator
        self.annealing_num_steps = annealing_num_steps
        # the operator's keys, with any override given here
        overrides = {
            "psi": psi_key,
            "lambda_": lambda_key,
            "action": action_key,
            "action_value": action_value_key,
            "chosen_action_value": chosen_action_value_key,
        }
        self.keys = operator.keys.replace(**{k: v for k, v in overrides.items() if v is not None})
        # the operator's action selection (GreedyQValueModule: encoding, mask, ties)
        self.action_selector = operator.make_action_selector(self.keys)
        k = self.keys
        # several policies: the task id picks the policy (or GPI's reward row)
        multi = isinstance(operator, GPIPolicy) or operator.num_policies is not None
        self.multi_policy = multi
        self.in_keys = [k.psi, k.lambda_] + ([k.task_id] if multi else [])
        self.in_keys += [k.action_mask] if k.action_mask is not None else []
        self.out_keys = [k.action_value, k.action, k.chosen_action_value]
        self.register_buffer(f"{name}_init", torch.tensor(init, device=device))
        self.register_buffer(f"{name}_end", torch.tensor(end, device=device))
        self.register_buffer(name, torch.tensor(init, device=device))

    @property
    def operator(self) -> SFValueOperator:
        return self._operator

    @property
    def annealed_value(self) -> torch.Tensor:
        """The current strength (``alpha`` or ``kappa``), a 0-d buffer."""
        return getattr(self, self.annealed_name)

    @property
    def spec(self):
        """Output spec, the operator's (same ``action`` encoding)."""
        return self._operator.spec

    def step(self, frames: int = 1) -> None:
        """Linear decay from ``init`` to ``end`` over ``annealing_num_steps`` frames."""
        name = self.annealed_name
        init, end = getattr(self, f"{name}_init"), getattr(self, f"{name}_end")
        value = self.annealed_value
        delta = (init - end) * (frames / self.annealing_num_steps)
        value.copy_(torch.maximum(end, value - delta))

    def explore_values(
        self, psi: torch.Tensor, packed_lambda: torch.Tensor
    ) -> tuple[torch.Tensor, dict]:
        raise NotImplementedError

    def _values(self, psi: torch.Tensor, packed_lambda: torch.Tensor) -> torch.Tensor:
        """The greedy values of the operator (a GPIPolicy: GPI's maximum) for ``psi``,
        ``Lambda``; the task ids of a multi-policy operator are those of the current
        tensordict."""
        op, task = self._operator, self.__dict__.get("_task")
        if isinstance(op, GPIPolicy):
            return op.gpi_values(psi, packed_lambda, task)[0]
        return op.action_values(psi, packed_lambda, task=task)

    # the keys, kept as attributes for compatibility
    psi_key = property(lambda self: self.keys.psi)
    lambda_key = property(lambda self: self.keys.lambda_)
    action_key = property(lambda self: self.keys.action)
    action_value_key = property(lambda self: self.keys.action_value)
    chosen_action_value_key = property(lambda self: self.keys.chosen_action_value)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        psi = tensordict.get(self.keys.psi)
        packed_lambda = tensordict.get(self.keys.lambda_)
        if self.multi_policy:
            self.__dict__["_task"] = self._operator.read_task(tensordict)
        action_value, extras = self.explore_values(psi, packed_lambda)
        for key, value in extras.items():
            tensordict.set(key, value)
        tensordict.set(self.keys.action_value, action_value)
        return self.action_selector(tensordict)

    def extra_repr(self) -> str:
        name = self.annealed_name
        return (
            f"{name}={self.annealed_value.item():.4g}, "
            f"{name}_init={getattr(self, name + '_init').item():g}, "
            f"{name}_end={getattr(self, name + '_end').item():g}, "
            f"annealing_num_steps={self.annealing_num_steps}"
        )


class LambdaNoiseExploration(_AnnealedSFExploration):
    """Guided exploration by noise on ``Lambda`` (Section 4.6 of the paper).

    Recomputes the action values with ``Lambda_hat = Lambda + eps * Lambda``::

        action_value = psi^T o + beta * tr(A Lambda_hat)
        action       = argmax of action_value  (the operator's encoding)

    and overwrites ``action_value``, ``action`` and ``chosen_action_value``. The
    noise ``eps`` is:

    * ``"uniform"`` (the paper's best): one scalar ``eps ~ U(-alpha, alpha)`` per
      sample, shared by all actions and entries, so ``Lambda_hat = (1 + eps) Lambda``
      and the second-order term is rescaled by ``1 + eps`` against the linear one;
    * ``"gaussian"``: one scalar ``eps ~ N(0, alpha^2)`` per sample;
    * ``"per_entry"``: independent ``eps_ij ~ U(-alpha, alpha)`` for every action and
      every packed entry (``Lambda_hat_ij = (1 + eps_ij) Lambda_ij``, still symmetric).

    ``alpha`` is annealed linearly from ``alpha_init`` to ``alpha_end`` over
    ``annealing_num_steps`` frames by :meth:`step`; with ``alpha = 0`` the module
    reproduces the greedy action of the operator. Noise is drawn from torch's
    global generator, as in ``EGreedyModule``.

    Args:
        operator (SFValueOperator): the operator that wrote ``psi`` and ``lambda``;
            its reward model (``o``, ``A``), ``beta`` and action encoding are used.
            It must have ``beta != 0``.
        noise (str): ``"uniform"``, ``"gaussian"`` or ``"per_entry"``. Defaults to
            ``"uniform"``.
        alpha_init (float): initial noise scale (``>= 0``). Defaults to ``1.0``.
        alpha_end (float): final noise scale (``<= alpha_init``). Defaults to ``0.1``.
        annealing_num_steps (int): frames over which ``alpha`` decays. Defaults to ``1000``.

    Keyword Args:
        psi_key, lambda_key, action_key, action_value_key, chosen_action_value_key
            (NestedKey, optional): override the operator's keys (its
            :class:`~torchrl_sosf.modules.SFKeys`, also the ``action_mask``, which is
            honoured as by the operator); ``None`` (default) keeps them.
        device (torch.device, optional): device of the ``alpha`` buffers.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_sosf.modules import LambdaNoiseExploration, make_sf_mlp
        >>> _ = torch.manual_seed(0)
        >>> op = make_sf_mlp(observation_dim=4, num_actions=4, feature_dim=3)
        >>> explore = LambdaNoiseExploration(op, alpha_init=2.0, alpha_end=0.0,
        ...                                  annealing_num_steps=100)
        >>> policy = TensorDictSequential(op, explore)
        >>> td = policy(TensorDict({"observation": torch.randn(5, 4)}, [5]))
        >>> td["action"].shape, td["action"].sum(-1).tolist()
        (torch.Size([5, 4]), [1, 1, 1, 1, 1])
        >>> explore.step(50); explore.alpha.item()
        1.0
        >>> explore.step(1000); explore.alpha.item()  # stops at alpha_end
        0.0
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):  # pass-through
        ...     td = policy(td)
        >>> bool((td["action"].argmax(-1) == td["action_value"].argmax(-1)).all())
        True
    """

    annealed_name = "alpha"

    def __init__(
        self,
        operator: SFValueOperator,
        noise: str = "uniform",
        alpha_init: float = 1.0,
        alpha_end: float = 0.1,
        annealing_num_steps: int = 1000,
        **kwargs,
    ) -> None:
        if noise not in LAMBDA_NOISES:
            raise ValueError(f"noise must be one of {LAMBDA_NOISES}, got {noise!r}")
        super().__init__(operator, alpha_init, alpha_end, annealing_num_steps, **kwargs)
        self.noise = noise

    def sample_eps(self, packed_lambda: torch.Tensor) -> torch.Tensor:
        """``eps`` broadcastable to ``packed_lambda`` [..., A, P], scaled by ``alpha``."""
        alpha = self.alpha.to(packed_lambda.dtype)
        if self.noise == "per_entry":
            shape = packed_lambda.shape
        else:  # one scalar per sample: shared by the policies, actions and entries
            lead = packed_lambda.dim() - (3 if self.multi_policy else 2)
            shape = (*packed_lambda.shape[:lead], *(1,) * (packed_lambda.dim() - lead))
        if self.noise == "gaussian":
            unit = torch.randn(shape, device=packed_lambda.device, dtype=packed_lambda.dtype)
        else:
            unit = torch.rand(shape, device=packed_lambda.device, dtype=packed_lambda.dtype)
            unit = unit.mul_(2).sub_(1)
        return unit * alpha

    def explore_values(self, psi: torch.Tensor, packed_lambda: torch.Tensor):
        eps = self.sample_eps(packed_lambda)
        lambda_hat = packed_lambda + eps * packed_lambda
        return self._values(psi, lambda_hat), {}

    def extra_repr(self) -> str:
        return f"noise={self.noise!r}, " + super().extra_repr()


class VarianceBonusExploration(_AnnealedSFExploration):
    """Optimism from the learned second moments (beyond the paper).

    With the occupancy mean ``m = (1 - gamma) psi`` and covariance
    ``C = (1 - gamma) Lambda - (1 - gamma)^2 psi psi^T`` (:func:`occupancy_covariance`),
    the per-step reward ``r(phi) = phi^T o + beta phi^T A phi`` has, to first order
    around ``m`` (delta method), the standard deviation under the occupancy::

        sigma = sqrt(max(g^T C g, 0)),   g = o + beta (A + A^T) m

    and the module acts greedily on::

        action_value = Q + kappa * sigma / (1 - gamma)

    i.e. on the value of the per-step reward shifted up by ``kappa`` standard
    deviations: actions whose future spreads over states of different reward are
    preferred while ``kappa`` is large. ``kappa`` anneals from ``kappa_init`` to
    ``kappa_end``; ``kappa = 0`` is the greedy policy. The exploration is
    deterministic given the state (no noise is drawn). Negative ``g^T C g`` (an
    estimation error: a true covariance is positive semi-definite) counts as 0.
    ``sigma`` is also written to ``reward_std_key`` (default ``"reward_std"``)
    [..., A] for analysis. Derivation and assumptions: ``docs/exploration.md``.

    Args:
        operator (SFValueOperator): as for :class:`LambdaNoiseExploration`.
        gamma (float): the discount ``psi`` and ``Lambda`` were learned with.
        kappa_init (float): initial bonus weight (``>= 0``). Defaults to ``1.0``.
        kappa_end (float): final bonus weight (``<= kappa_init``). Defaults to ``0.0``.
        annealing_num_steps (int): frames over which ``kappa`` decays. Defaults to ``1000``.

    Keyword Args:
        reward_std_key (NestedKey): where ``sigma`` is written. Defaults to ``"reward_std"``.
        other keys and ``device``: as for :class:`LambdaNoiseExploration`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl_sosf.modules import VarianceBonusExploration, make_sf_mlp
        >>> op = make_sf_mlp(observation_dim=4, num_actions=4, feature_dim=3)
        >>> explore = VarianceBonusExploration(op, gamma=0.9, kappa_init=1.0)
        >>> td = TensorDictSequential(op, explore)(TensorDict({"observation": torch.randn(5, 4)}, [5]))
        >>> td["reward_std"].shape, bool((td["reward_std"] >= 0).all())
        (torch.Size([5, 4]), True)
    """

    annealed_name = "kappa"

    def __init__(
        self,
        operator: SFValueOperator,
        gamma: float,
        kappa_init: float = 1.0,
        kappa_end: float = 0.0,
        annealing_num_steps: int = 1000,
        *,
        reward_std_key: NestedKey = "reward_std",
        **kwargs,
    ) -> None:
        super().__init__(operator, kappa_init, kappa_end, annealing_num_steps, **kwargs)
        if self.multi_policy:
            raise ValueError(
                "VarianceBonusExploration supports single-policy operators only "
                "(num_policies=None); use LambdaNoiseExploration or EGreedyModule with "
                "several policies / GPIPolicy"
            )
        gamma = check_number("gamma", gamma, minimum=0)
        if gamma >= 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
        self.gamma = gamma
        self.reward_std_key = reward_std_key
        self.out_keys = [*self.out_keys, reward_std_key]

    def reward_std(self, psi: torch.Tensor, packed_lambda: torch.Tensor) -> torch.Tensor:
        """``sigma`` [..., A]: delta-method std of the per-step reward under the occupancy."""
        op = self._operator
        mean, cov = occupancy_covariance(psi, packed_lambda, self.gamma)
        A = op.reward.matrix()
        grad = op.reward.o + op.beta * mean @ (A + A.T)  # dr/dphi at the mean (A^T + A) m
        var = (grad.unsqueeze(-2) @ cov @ grad.unsqueeze(-1)).squeeze(-1).squeeze(-1)
        return var.clamp_min(0.0).sqrt()

    def explore_values(self, psi: torch.Tensor, packed_lambda: torch.Tensor):
        sigma = self.reward_std(psi, packed_lambda)
        q = self._operator.action_values(psi, packed_lambda)
        bonus = self.kappa.to(q.dtype) * sigma / (1.0 - self.gamma)
        return q + bonus, {self.reward_std_key: sigma}

    def extra_repr(self) -> str:
        return f"gamma={self.gamma}, " + super().extra_repr()
