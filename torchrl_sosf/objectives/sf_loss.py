"""``SecondOrderSFLoss``: the four losses of second-order successor features."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, cast

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from torchrl_sosf._compat import priority_weight, reduce_loss
from torchrl_sosf._validation import check_number, is_int
from torchrl_sosf.modules.packed import packed_diagonal, packed_outer
from torchrl_sosf.modules.reward import SecondOrderReward, task_index
from torchrl_sosf.modules.value_operator import SFValueOperator
from torchrl_sosf.objectives._checks import check_batch
from torchrl_sosf.objectives.reward_loss import (
    LOSS_FUNCTIONS,
    _check_loss_options,
    _next_key,
    _read_task,
    _reward_regression,
)

__all__ = ["SecondOrderSFLoss", "LOSS_FUNCTIONS", "TERMINAL_MODES"]

# how a terminal transition ends the psi / Lambda recursion (see the class docstring)
TERMINAL_MODES = ("stop", "absorbing")


class _Batch(NamedTuple):
    """What the loss reads from a batch of transitions, shaped for the maths."""

    obs: list[torch.Tensor]  # observations of s, in the operator's in_keys order
    next_obs: list[torch.Tensor]  # the same for s'
    reward: torch.Tensor  # [*B]
    continuing: torch.Tensor  # [*B, 1], 0 where s' is terminal
    taken: torch.Tensor  # [*B] index of the action taken
    weights: torch.Tensor | None  # [*B] importance weights, if any
    task: torch.Tensor | None = None  # [*B] task id (policy and reward row), multi-task only
    n_step: _NStep | None = None  # the n-step entries, with q_n_step only
    policy: torch.Tensor | None = None  # [*B] the policy of each task (policy_of_task)


class _NStep(NamedTuple):
    """The n-step entries of :class:`~torchrl_sosf.data.NStepReturns`."""

    obs: list[torch.Tensor]  # s_{t+k}, in the operator's in_keys order
    reward: torch.Tensor  # [*B] sum_{i<k} gamma^i r_{t+i}
    discount: torch.Tensor  # [*B] gamma^k, 0 where s_{t+k} is terminal
    path: list[torch.Tensor] | None = None  # [*B, n, *obs] s_{t+1..t+n} (sf_n_step only)
    path_weights: torch.Tensor | None = None  # [*B, n] gamma^j where j < k, else 0


class _Targets(NamedTuple):
    """Bellman targets, from the lagged networks (no gradient)."""

    psi: torch.Tensor  # [*B, z]
    lambda_: torch.Tensor | None  # [*B, z(z+1)/2]
    q: torch.Tensor  # [*B], for the priority


class SecondOrderSFLoss(LossModule):
    """Losses of the second-order successor-feature model (Section 3.2, Eq. 5-9).

    Given transitions ``(s, a, r, s')`` in TorchRL layout (``("next", "reward")`` is
    the reward received after ``action`` in ``observation``), it returns:

    * ``loss_reconstruction``: ``|| s - g(phi(s)) ||^2`` (absent without decoder);
    * ``loss_psi``: ``|| phi^-(s') + gamma (1 - terminated) psi^-(s', a*) - psi(s, a) ||^2``;
    * ``loss_lambda``: the same for packed ``Lambda`` with cumulant
      ``phi^-(s') phi^-(s')^T`` (absent when ``beta == 0``);
    * ``loss_reward``: ``(r - phi(s')^T o - beta phi(s')^T A phi(s'))^2`` (Eq. 8,
      with the paper's sign; Section 4.4's ``+`` is a typo);
    * ``loss_q`` (only with ``q_td_weight > 0``, not the paper's): ``q_td_weight *
      (r + gamma (1 - terminated) Q^-(s', a*) - Q(s, a))^2`` for the implied ``Q(s,
      a) = psi^T o + beta tr(A Lambda)``, a DQN's TD loss on the same value; with
      ``q_n_step=True`` its target is the n-step return ``R_k + gamma^k (1 -
      terminated_k) Q^-(s_{t+k}, a*)`` (:class:`~torchrl_sosf.data.NStepReturns`).

    where ``a* = argmax_a psi^-(s', a)^T o + beta tr(A Lambda^-(s', a))`` and the
    ``-`` superscript marks the lagged target parameters of encoder, psi and Lambda
    (``o`` and ``A`` have a target copy only with ``lagged_reward=True``). Truncated
    transitions bootstrap, terminated ones do not.

    **n-step successor features** (``sf_n_step=True``, not the paper's): the psi and
    Lambda targets sum the cumulants of the whole window of
    :class:`~torchrl_sosf.data.NStepReturns` (``path=True``), ``sum_{j<k} gamma^j
    phi^-(s_{t+j+1}) + gamma^k (1 - terminated_k) psi^-(s_{t+k}, a*)`` (and the same
    with ``phi phi^T`` for Lambda), as n-step returns do for a reward: what the
    features ahead are reaches the heads ``k`` steps per target copy, not one.
    ``k < n`` where an episode ends inside the window (tested against the closed form
    of a tabular chain).

    Conventions (and why): the cumulant of ``psi`` and ``Lambda`` and the reward
    regression both use the features of the *next* state ``s'``, matching Eq. 3-4
    and TorchRL's reward layout; then ``Q(s, a) = psi(s, a)^T o + beta tr(A
    Lambda(s, a))`` is exactly the expected discounted return of rewards
    ``r_{t+1} = phi(s_{t+1})^T o + beta phi^T A phi`` (tested on tabular MDPs).

    Gradient routing (Section 3.2): ``loss_psi`` and ``loss_lambda`` see
    ``phi.detach()`` and never reach the encoder; ``loss_reconstruction`` trains
    encoder and decoder; ``loss_reward`` trains encoder, ``o`` and ``A``. The sum of
    the outputs can be minimised jointly, or the two disjoint groups of
    :meth:`parameter_groups` can be updated alternately as in the paper. With
    ``td_trains_encoder=True`` (not the paper's) the psi and Lambda TD losses also
    train the encoder, as a DQN's TD loss trains its conv layers: features then
    learn what predicts the future features (e.g. a small goal in view), not only
    what reconstructs the image and the reward. Minimise the sum jointly then: the
    ``"successor"`` group of :meth:`parameter_groups` holds no encoder parameter.

    ``loss_q`` (``q_td_weight > 0``, not the paper's) trains the encoder and the psi
    and Lambda heads by the TD error of the value they imply, with ``o`` and ``A``
    held fixed (they stay the reward's weights, learned by ``loss_reward`` only, so
    that transfer still re-learns just them). The psi / Lambda TD losses keep their
    routing (``td_trains_encoder``). Why: the psi TD loss spends its capacity on all
    ``z`` (and ``z(z+1)/2``) coordinates equally, while control needs only the one
    direction ``o`` that the value reads, and a paper-routed encoder has no reason to
    encode what tells the actions apart (a small goal in view, Doom): ``loss_q``
    gives both the signal a DQN's conv layers get. Minimise the sum jointly then.

    Transfer (Section 4.4, Appendix E) is a separate loss,
    :class:`~torchrl_sosf.objectives.SFRewardLoss`: it re-initialises ``o``, ``L``,
    ``R``, freezes everything else and computes only ``loss_reward``. SF transfer
    (Barreto et al. 2017: psi and Lambda keep learning, under the new task's greedy
    policy) is this loss with ``freeze_encoder=True`` on a model whose reward was reset
    (:meth:`~torchrl_sosf.modules.SecondOrderReward.reinitialise_`); fine-tuning is this
    loss on the loaded model (docs/transfer.md).

    **Several tasks** (an operator with ``num_policies=P``): each transition's task
    id ``k`` (int64, read at ``task_id`` or ``("next", task_id)``, in ``[0, P)``)
    picks the policy and the reward row it trains: ``psi_k`` and ``Lambda_k`` by TD
    with ``a* = argmax_a Q_{k,k}(s', a)`` of the lagged networks, and the reward
    regression on row ``k``. The heads still run once for all policies.

    **Terminal transitions** (``terminal``): ``"stop"`` (default) ends the
    recursion at a terminal ``s'`` (``psi(s, a) = phi(s')``): right for one task, or
    for terminations every task shares. With several tasks whose episodes end at
    their own goals (Axes), ``psi_j`` then carries task ``j``'s termination into
    every other task's value: GPI rates "reach goal ``j``, after which nothing more
    is paid" as good for any task with negative rewards. ``"absorbing"`` learns the
    SFs of the shared, non-terminating dynamics instead: a terminal ``s'`` repeats
    forever (``psi(s, a) = phi(s') / (1 - gamma)``, ``Lambda(s, a) = phi phi^T / (1 -
    gamma)``, and the reward regression error of that ``s'`` is weighted by ``1 / (1
    - gamma)``), so what the end of an episode is worth is each task's reward of
    ``s'``. Exact in the tabular case (for a task with reward 0 at its goal the two
    give the same ``Q_{k,k}``), but with ``gamma = 0.99`` every error of the learned
    reward and SFs at terminal states is multiplied by 100. For GPI to goals no
    training policy visits, use ``"absorbing"`` with a short horizon (``gamma=0.5``
    on Axes): with ``gamma = 0.99`` GPI avoids every training goal and reaches no
    test goal either (docs/concepts.md, "Several tasks and GPI", has the exact and
    the learned measurements).

    Args:
        value_operator (SFValueOperator): the model.

    Keyword Args:
        gamma (float): discount in ``[0, 1)``. Defaults to ``0.99``.
        beta (float, optional): weight of the second-order term; defaults to the
            operator's ``beta``.
        delay_value (bool): keep lagged target copies of the encoder, psi and
            Lambda parameters (update them with ``SoftUpdate`` / ``HardUpdate``).
            Defaults to ``True``.
        loss_function (str): ``"l2"`` (default), ``"l1"`` or ``"smooth_l1"``.
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` over the batch.
        diagnostics (bool): also return detached monitoring values (``td_error``,
            ``td_error_psi``, ``td_error_lambda``, ``lambda_trace``, ``reward_error``,
            ``psi_norm``). They cost about 10% of an update on small models; a
            training loop can switch the attribute on only for the updates it logs.
            Defaults to ``True``.
        terminal (str): ``"stop"`` or ``"absorbing"``, see above. Defaults to
            ``"stop"``.
        td_trains_encoder (bool): let ``loss_psi`` and ``loss_lambda`` train the
            encoder too (see "Gradient routing"). Defaults to ``False`` (the paper's).
        q_td_weight (float): weight ``>= 0`` of ``loss_q``, the TD loss of the
            implied Q-value (see "Gradient routing"). Defaults to ``0.0`` (the
            paper's: no ``loss_q``).
        double_q (bool): Double DQN's target: ``a*`` is the argmax of the online
            networks' Q at ``s'``, and the lagged networks' psi, Lambda and Q at that
            ``a*`` make the targets. Lowers the overestimation a max over noisy values
            builds up (e.g. in states the agent can stay in). Defaults to ``False``
            (the paper's: ``a*`` of the lagged networks).
        sf_n_step (bool): the psi / Lambda TD losses use the n-step targets above,
            from the n-step entries and their ``path`` (``NStepReturns(..., path=True)``,
            built with this loss's ``gamma``). Needs ``terminal="stop"``. Defaults to
            ``False`` (one-step, the paper's).
        lagged_reward (bool): keep a lagged copy of the reward model (``o``, ``L``,
            ``R``), updated by the same ``SoftUpdate`` / ``HardUpdate`` as the other
            target parameters, and rate ``a*`` in every target with it: the target Q
            is then frozen between target updates, as a DQN's is, instead of moving
            with the online reward weights. Defaults to ``False`` (the paper's).
        reward_scale (float): a factor ``> 0`` on the reward before the reward
            regression and ``loss_q`` (the values are then in scaled units; the
            greedy policy is unchanged). Defaults to ``1.0``.
        reconstruction_weight (float): factor ``>= 0`` on ``loss_reconstruction``.
            Defaults to ``1.0`` (Eq. 9).
        reward_weight (float): factor ``>= 0`` on ``loss_reward``. Defaults to
            ``1.0`` (Eq. 9).
        sf_td_weight (float): factor ``>= 0`` on ``loss_psi`` and ``loss_lambda``.
            ``0`` leaves the heads to ``loss_q`` alone (needs ``q_td_weight > 0``): a
            DQN whose Q layer is factored as ``psi^T o + beta tr(A Lambda)``, a control
            that separates the SF TD losses from the factored read-out; its psi and
            Lambda are then no longer successor features, so it does not transfer.
            Defaults to ``1.0`` (the paper's).
        reconstruction_batch (int, optional): decode only the first this many
            transitions of each batch (its order is the sampler's random one) for
            ``loss_reconstruction``, a subsample estimate of the same mean: the decoder's
            forward and backward cost that share of the batch (Doom, ``preset=cpu``: the
            decoder is ~1/4 of an update). Not the paper's, and another loss than the
            whole batch's (the other losses are unchanged); needs ``reduction`` ``"mean"``
            or ``"sum"`` (``"sum"`` then sums the subsample). Defaults to ``None`` (the
            whole batch).
        q_n_step (bool): ``loss_q`` (and the priority) bootstrap from the n-step
            entries under ``n_step`` that :class:`~torchrl_sosf.data.NStepReturns`
            writes (a collector ``postproc``, built with this loss's ``gamma``):
            ``R_k + gamma^k (1 - terminated_k) Q^-(s_{t+k}, a*)``. A goal's reward then
            reaches the value ``k`` steps back per target copy, not one. The reward
            regression stays one-step; the psi / Lambda TD losses too, unless
            ``sf_n_step``. Needs ``q_td_weight > 0`` and ``terminal="stop"``. Defaults
            to ``False`` (one-step).
        policy_of_task (sequence of int, optional): for a multi-task operator whose
            reward has more rows than it has policies (a transfer that added the test
            tasks' rows): task ``t`` (reward row ``t``) trains and bootstraps policy
            ``policy_of_task[t]``; one entry per reward row. Defaults to ``None``
            (task ``k`` is policy ``k``).
        freeze_encoder (bool): freeze the encoder and the decoder (``requires_grad``
            set to ``False`` at construction): ``phi`` is computed without a graph,
            ``loss_reconstruction`` is left out, ``loss_reward`` trains ``o``, ``L``,
            ``R`` only and the TD losses train the psi / Lambda heads only. The
            ``sf`` transfer mode. Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_sosf.modules import make_sf_mlp
        >>> from torchrl_sosf.objectives import SecondOrderSFLoss
        >>> op = make_sf_mlp(4, 3, feature_dim=5, beta=1.0)
        >>> loss = SecondOrderSFLoss(op, gamma=0.9)
        >>> updater = SoftUpdate(loss, tau=0.01)
        >>> n = 8
        >>> data = TensorDict({
        ...     "observation": torch.randn(n, 4),
        ...     "action": torch.nn.functional.one_hot(torch.randint(3, (n,)), 3),
        ...     ("next", "observation"): torch.randn(n, 4),
        ...     ("next", "reward"): torch.randn(n, 1),
        ...     ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
        ...     ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        ... }, [n])
        >>> out = loss(data)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_lambda', 'loss_psi', 'loss_reconstruction', 'loss_reward']
        >>> total = sum(v for k, v in out.items() if k.startswith("loss_"))
        >>> total.backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes (change them with :meth:`set_keys`).

        Attributes:
            action (NestedKey): action taken. Defaults to ``"action"``.
            reward (NestedKey): reward, read under ``"next"``. Defaults to ``"reward"``.
            done (NestedKey): done flag, read under ``"next"``. Defaults to ``"done"``.
            terminated (NestedKey): termination flag, read under ``"next"``;
                only termination stops bootstrapping. Defaults to ``"terminated"``.
            reconstruction_target (NestedKey): what the decoder reconstructs; ``None``
                means the operator's first ``in_key``. Defaults to ``None``.
            priority (NestedKey): where the per-sample TD error of the implied
                Q-value is written. Defaults to ``"td_error"``.
            priority_weight (NestedKey): importance weights, if present (a weighted
                mean is ``sum(w * loss) / sum(w)``, TorchRL's ``_reduce_loss``).
                Defaults to ``"priority_weight"``.
            task_id (NestedKey): task of each transition (multi-task operators),
                read at the root or under ``"next"``. Defaults to the operator's
                ``keys.task_id`` (``"task_id"``).
            n_step (NestedKey): where the n-step entries are (``q_n_step=True``):
                the observations, ``"reward"``, ``"terminated"`` and ``"steps"``
                under it. Defaults to ``"n_step"``.
        """

        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        reconstruction_target: NestedKey | None = None
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"
        task_id: NestedKey = "task_id"
        n_step: NestedKey = "n_step"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_reconstruction", "loss_psi", "loss_lambda", "loss_reward"]

    encoder_network: nn.Module
    encoder_network_params: TensorDictParams
    target_encoder_network_params: TensorDictParams
    psi_network: nn.Module
    psi_network_params: TensorDictParams
    target_psi_network_params: TensorDictParams
    lambda_network: nn.Module
    lambda_network_params: TensorDictParams
    target_lambda_network_params: TensorDictParams
    reward_network: nn.Module
    reward_network_params: TensorDictParams
    target_reward_network_params: TensorDictParams

    def __init__(
        self,
        value_operator: SFValueOperator,
        *,
        gamma: float = 0.99,
        beta: float | None = None,
        delay_value: bool = True,
        loss_function: str = "l2",
        reduction: str = "mean",
        diagnostics: bool = True,
        terminal: str = "stop",
        td_trains_encoder: bool = False,
        q_td_weight: float = 0.0,
        double_q: bool = False,
        q_n_step: bool = False,
        sf_n_step: bool = False,
        lagged_reward: bool = False,
        reward_scale: float = 1.0,
        reconstruction_weight: float = 1.0,
        reward_weight: float = 1.0,
        sf_td_weight: float = 1.0,
        reconstruction_batch: int | None = None,
        freeze_encoder: bool = False,
        policy_of_task: Sequence[int] | None = None,
    ) -> None:
        if not isinstance(value_operator, SFValueOperator):
            raise TypeError(
                f"value_operator must be an SFValueOperator, got {type(value_operator).__name__}"
            )
        if terminal not in TERMINAL_MODES:
            raise ValueError(f"terminal must be one of {TERMINAL_MODES}, got {terminal!r}")
        gamma = float(gamma)
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        beta = _check_loss_options(value_operator, beta, loss_function, reduction)
        super().__init__()
        self._in_keys: list[NestedKey] | None = None
        self.gamma = gamma
        self.beta = beta
        self.delay_value = delay_value
        self.loss_function = loss_function
        self.reduction = reduction
        self.diagnostics = diagnostics
        _check_flags(
            td_trains_encoder=td_trains_encoder,
            double_q=double_q,
            q_n_step=q_n_step,
            sf_n_step=sf_n_step,
            lagged_reward=lagged_reward,
            freeze_encoder=freeze_encoder,
        )
        self.q_td_weight = _check_q_td_weight(q_td_weight)
        self.sf_td_weight = check_number("sf_td_weight", sf_td_weight, minimum=0)
        _check_combinations(
            q_n_step,
            sf_n_step,
            self.q_td_weight,
            self.sf_td_weight,
            terminal,
            freeze_encoder,
            td_trains_encoder,
        )
        self.td_trains_encoder = td_trains_encoder
        self.double_q = double_q
        self.q_n_step = q_n_step
        self.sf_n_step = sf_n_step
        self.lagged_reward = lagged_reward
        self.freeze_encoder = freeze_encoder
        if freeze_encoder:  # before convert_to_functional, which keeps these Parameters
            for module in (value_operator.encoder, value_operator.decoder):
                for p in module.parameters() if module is not None else ():
                    p.requires_grad_(False)
        self.reward_scale = check_number("reward_scale", reward_scale, minimum=0)
        if self.reward_scale == 0:
            raise ValueError("reward_scale must be a finite number > 0, got 0")
        self.reconstruction_weight = check_number(
            "reconstruction_weight", reconstruction_weight, minimum=0
        )
        self.reward_weight = check_number("reward_weight", reward_weight, minimum=0)
        _check_reconstruction_batch(reconstruction_batch, reduction)
        self.reconstruction_batch = reconstruction_batch

        # Kept outside the module tree: its parameters live in the functional
        # TensorDictParams below (and in the plain reward / decoder children).
        self.__dict__["value_operator"] = value_operator
        self.has_lambda = beta != 0
        self._convert_networks(value_operator, delay_value, lagged_reward)
        self.reward_model = value_operator.reward
        self.decoder = value_operator.decoder
        self.terminal = terminal
        self.num_policies = value_operator.num_policies
        if self.num_policies is not None and value_operator.keys.task_id != "task_id":
            self.set_keys(task_id=value_operator.keys.task_id)
        self.policy_of_task: torch.Tensor | None
        table = _policy_table(policy_of_task, value_operator)
        self.register_buffer("policy_of_task", table, persistent=False)  # not checkpointed

    def _convert_networks(self, op: SFValueOperator, delay_value: bool, lagged_reward: bool):
        """The functional online (and lagged) parameters: encoder, psi and Lambda heads,
        and, with ``lagged_reward``, the reward model (before the plain child that then
        shares its parameters)."""
        self.convert_to_functional(op.encoder, "encoder_network", create_target_params=delay_value)
        self.convert_to_functional(op.psi_head, "psi_network", create_target_params=delay_value)
        if self.has_lambda:
            self.convert_to_functional(
                op.lambda_head, "lambda_network", create_target_params=delay_value
            )
        if lagged_reward:
            self.convert_to_functional(op.reward, "reward_network", create_target_params=True)

    # -- keys -----------------------------------------------------------------
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            op = self.value_operator
            keys = [
                self.tensor_keys.action,
                ("next", self.tensor_keys.reward),
                ("next", self.tensor_keys.done),
                ("next", self.tensor_keys.terminated),
                *op.observation_keys,
                *[_next_key(key) for key in op.observation_keys],
            ]
            if op.num_policies is not None:
                keys.append(self.tensor_keys.task_id)
            if self.q_n_step or self.sf_n_step:
                keys += [self._n_step_key(k) for k in (*op.observation_keys, *_N_STEP_ENTRIES)]
            if self.sf_n_step:
                keys += [self._n_step_key(("path", k)) for k in op.observation_keys]
            self._in_keys = list(dict.fromkeys(keys))
        return self._in_keys

    def _n_step_key(self, key: NestedKey) -> NestedKey:
        return unravel_key((self.tensor_keys.n_step, key))

    def make_value_estimator(self, value_type=None, **hyperparams):
        raise NotImplementedError(
            "SecondOrderSFLoss builds its own Bellman targets for psi and Lambda; "
            "pass gamma to the constructor instead of calling make_value_estimator."
        )

    # -- parameter groups -------------------------------------------------------
    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Disjoint parameter groups for alternating updates.

        ``"features"``: encoder, decoder and reward (``o``, ``L``, ``R``), trained by
        ``loss_reconstruction + loss_reward``; ``"successor"``: psi and Lambda heads,
        trained by ``loss_psi + loss_lambda`` (:attr:`GROUP_LOSSES`). With
        ``freeze_encoder``, ``"features"`` holds only ``o``, ``L``, ``R``.
        """
        features = []
        if not self.freeze_encoder:
            features += list(self.encoder_network_params.values(True, True))
            if self.decoder is not None:
                features += list(self.decoder.parameters())
        features += list(self.reward_model.parameters())
        successor = list(self.psi_network_params.values(True, True))
        if self.has_lambda:
            successor += list(self.lambda_network_params.values(True, True))
        return {
            "features": [p for p in features if isinstance(p, nn.Parameter)],
            "successor": [p for p in successor if isinstance(p, nn.Parameter)],
        }

    GROUP_LOSSES = {
        "features": ("loss_reconstruction", "loss_reward"),
        "successor": ("loss_psi", "loss_lambda"),
    }

    # -- forward --------------------------------------------------------------
    def _online(self, name: str):
        """Context that puts the online parameters of ``name`` into its module.

        The online TensorDictParams normally hold the very Parameter objects of the
        operator's modules, so the swap is skipped (it costs more than the small
        networks' forward); it is only done if they were ever replaced.
        """
        shared = self.__dict__.setdefault("_online_shared", {})
        if name not in shared:
            module = getattr(self, name)
            params = getattr(self, f"{name}_params")
            own = dict(module.named_parameters())
            shared[name] = all(
                own.get(".".join(k) if isinstance(k, tuple) else k) is v
                for k, v in params.items(True, True)
                if isinstance(v, nn.Parameter)
            )
        if shared[name]:
            return contextlib.nullcontext()
        return getattr(self, f"{name}_params").to_module(getattr(self, name))

    def _target(self, name: str) -> nn.Module:
        """A copy of module ``name`` bound, once, to its lagged parameters.

        ``SoftUpdate`` / ``HardUpdate`` and ``load_state_dict`` write the target
        tensors in place, so the copy always sees the current lagged values and
        no per-call parameter swap is needed.
        """
        cache = self.__dict__.setdefault("_target_modules", {})
        if name not in cache:
            module = copy.deepcopy(getattr(self, name))
            getattr(self, f"target_{name}_params").to_module(module)
            cache[name] = module
        return cache[name]

    def _apply(self, fn, *args, **kwargs):
        # a cast / move may create new tensors: re-check and re-bind lazily
        self.__dict__.pop("_online_shared", None)
        self.__dict__.pop("_target_modules", None)
        return super()._apply(fn, *args, **kwargs)

    def _action_index(self, action: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        """Index [*batch] of the taken action (one-hot, or categorical with or
        without a trailing singleton dim)."""
        if self.value_operator.action_space == "one-hot":
            return action.argmax(-1)
        return action.long().reshape(batch_shape)

    def _policy(self, values: torch.Tensor, batch: _Batch) -> torch.Tensor:
        """The values [..., A, w] of each transition's own policy (multi-task), or as is."""
        if batch.policy is None:
            return values
        return self.value_operator.select_policy(values, batch.policy)

    @staticmethod
    def _pick(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """``values[..., index, :]`` for values [..., A, width] and index [...]."""
        gather_index = index[..., None, None].expand(*index.shape, 1, values.shape[-1])
        return values.gather(-2, gather_index).squeeze(-2)

    def _reduce(self, per_sample: torch.Tensor, tensordict, batch: _Batch) -> torch.Tensor:
        """TorchRL's reduction (``reduction``, importance weights, loss masks)."""
        return reduce_loss(self, per_sample, tensordict, batch.weights)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Computes the losses on a batch of transitions; see the class docstring."""
        check_batch(self, tensordict)  # a missing key / wrong action layout, named
        batch = self._read(tensordict)
        # phi and the heads' input (phi itself, or the encoder's hidden layer)
        (phi, phi_next), (head_in, head_in_next) = self._online_features(batch)
        targets = self._targets(batch, head_in_next)
        # the psi / Lambda TD losses reach the encoder only with td_trains_encoder
        psi, loss_psi = self._psi_loss(head_in, batch, targets, tensordict)
        out = {"loss_psi": loss_psi}
        lam = None
        if self.has_lambda:
            lam, out["loss_lambda"] = self._lambda_loss(head_in, batch, targets, tensordict)
        if self.sf_td_weight != 1.0:
            for key in ("loss_psi", "loss_lambda"):
                if key in out:
                    out[key] = self.sf_td_weight * out[key]
        reward_pred, out["loss_reward"] = self._reward_loss(phi_next, batch, tensordict)
        if self.reward_weight != 1.0:
            out["loss_reward"] = self.reward_weight * out["loss_reward"]
        if self.q_td_weight > 0:
            out["loss_q"] = self._q_loss(head_in, psi, lam, batch, targets, tensordict)
        if self.decoder is not None and not self.freeze_encoder:
            out["loss_reconstruction"] = self._reconstruction_loss(phi, tensordict, batch)
            if self.reconstruction_weight != 1.0:
                out["loss_reconstruction"] = self.reconstruction_weight * out["loss_reconstruction"]
        with torch.no_grad():
            self._priority_and_diagnostics(tensordict, out, psi, lam, reward_pred, batch, targets)
        return TensorDict(out, [])

    # -- the pieces of forward, in its order ----------------------------------------
    def _read(self, tensordict: TensorDictBase) -> _Batch:
        op, keys, shape = self.value_operator, self.tensor_keys, tensordict.shape
        reward = tensordict.get(("next", keys.reward)).reshape(shape) * self.reward_scale
        terminated = tensordict.get(("next", keys.terminated)).reshape(*shape, 1)
        weights = priority_weight(self, tensordict)
        task = policy = None
        if self.policy_of_task is not None:  # task t: reward row t, policy policy_of_task[t]
            task = _read_task(tensordict, keys.task_id, len(self.policy_of_task), "tasks")
            policy = self.policy_of_task[task]
        elif op.num_policies is not None:
            task = policy = _read_task(tensordict, keys.task_id, op.num_policies, "policies")
        return _Batch(
            obs=[tensordict.get(key) for key in op.observation_keys],
            next_obs=[tensordict.get(_next_key(key)) for key in op.observation_keys],
            reward=reward,
            continuing=(~terminated.bool()).to(reward.dtype),
            taken=self._action_index(tensordict.get(keys.action), shape),
            weights=None if weights is None else weights.reshape(shape),
            task=task,
            n_step=self._read_n_step(tensordict) if self.q_n_step or self.sf_n_step else None,
            policy=policy,
        )

    def _read_n_step(self, tensordict: TensorDictBase) -> _NStep:
        shape = tensordict.shape

        def get(name):
            value = tensordict.get(self._n_step_key(name), None)
            if value is None:
                flag = "sf_n_step" if self.sf_n_step else "q_n_step"
                path = ", path=True" if self.sf_n_step else ""
                raise KeyError(
                    f"{type(self).__name__}({flag}=True): the batch has no "
                    f"{self._n_step_key(name)}; add torchrl_sosf.data.NStepReturns(n_steps, "
                    f"gamma={self.gamma}{path}) as the collector's postproc"
                )
            return value

        keys = self.value_operator.observation_keys
        obs = [get(k) for k in keys]
        reward = get("reward").reshape(shape) * self.reward_scale
        continuing = (~get("terminated").reshape(shape).bool()).to(reward.dtype)
        steps = get("steps").reshape(shape).to(reward.dtype)
        path = weights = None
        if self.sf_n_step:
            path = [get(("path", k)) for k in keys]
            n = path[0].shape[len(shape)]
            j = torch.arange(n, device=reward.device, dtype=reward.dtype)
            weights = torch.where(j < steps.unsqueeze(-1), self.gamma**j, 0.0)
        return _NStep(
            obs=obs,
            reward=reward,
            discount=self.gamma**steps * continuing,
            path=path,
            path_weights=weights,
        )

    def _online_features(self, batch: _Batch):
        """Online ``(phi(s), phi(s'))`` and the heads' inputs at ``s`` and ``s'``, in one
        encoder call."""
        shape = batch.reward.shape
        grad = torch.no_grad() if self.freeze_encoder else contextlib.nullcontext()
        with self._online("encoder_network"), grad:
            phi, head_in = self.value_operator.encode(
                *(_cat_batch(o, no, len(shape)) for o, no in zip(batch.obs, batch.next_obs))
            )
        both = _split_batch(phi, shape)
        return both, both if head_in is phi else _split_batch(head_in, shape)

    @torch.no_grad()
    def _targets(self, batch: _Batch, online_head_in_next: torch.Tensor | None = None) -> _Targets:
        """Bellman targets from the lagged networks; ``o`` and ``A`` are the online ones
        (with ``double_q``, ``a*`` is the online networks' choice at ``s'``, from
        the heads' input ``online_head_in_next`` when the caller has it)."""
        phi_next, psi_next, lambda_next, q_best, best = self._bootstrap(
            batch.next_obs, batch, online_head_in_next
        )
        discount = self.gamma * batch.continuing
        psi_target = phi_next + discount * self._pick(psi_next, best)
        lambda_target = None
        if self.has_lambda:
            lambda_target = packed_outer(phi_next) + discount * self._pick(lambda_next, best)
        q_target = batch.reward + self.gamma * batch.continuing.squeeze(-1) * q_best
        if batch.n_step is not None:  # R_k + gamma^k (1 - terminated_k) Q^-(s_{t+k}, a*)
            _, psi_k, lambda_k, q_best_k, best_k = self._bootstrap(batch.n_step.obs, batch)
            if self.q_n_step:
                q_target = batch.n_step.reward + batch.n_step.discount * q_best_k
            if self.sf_n_step:  # sum_{j<k} gamma^j phi^-(s_{t+j+1}) + gamma^k psi^-(s_{t+k})
                step = batch.n_step
                weights, discount_k = step.path_weights.unsqueeze(-1), step.discount.unsqueeze(-1)
                phi_path = self._target_features(step.path, len(batch.reward.shape))
                psi_target = (weights * phi_path).sum(-2) + discount_k * self._pick(psi_k, best_k)
                if self.has_lambda:
                    outer = (weights * packed_outer(phi_path)).sum(-2)
                    lambda_target = outer + discount_k * self._pick(lambda_k, best_k)
        if self.terminal == "absorbing":  # a terminal s' repeats forever
            ended = batch.continuing == 0
            forever = 1.0 / (1.0 - self.gamma)
            psi_target = torch.where(ended, phi_next * forever, psi_target)
            if lambda_target is not None:
                lambda_target = torch.where(ended, packed_outer(phi_next) * forever, lambda_target)
            q_target = torch.where(ended.squeeze(-1), batch.reward * forever, q_target)
        return _Targets(psi=psi_target, lambda_=lambda_target, q=q_target)

    def _bootstrap(self, obs: list[torch.Tensor], batch: _Batch, online_head_in=None):
        """The lagged networks at ``obs`` (``s'``, or ``s_{t+k}``): ``phi^-``, ``psi^-``,
        ``Lambda^-`` of every action, ``Q^-(obs, a*)`` and ``a*`` (with ``double_q``, the
        online networks' choice, from their heads' input ``online_head_in`` when the
        caller has it)."""
        op = self.value_operator
        phi, head_in = op.encode(*obs, encoder=self._target("encoder_network"))
        lead = phi.shape[:-1]
        psi = op.reshape_head(self._target("psi_network")(head_in), "psi_head", lead)
        lam = None
        if self.has_lambda:
            lam = op.reshape_head(self._target("lambda_network")(head_in), "lambda_head", lead)
        if batch.policy is not None:  # policy k of task k (or policy_of_task), reward row k
            psi = op.select_policy(psi, batch.policy)
            if lam is not None:
                lam = op.select_policy(lam, batch.policy)
        reward: SecondOrderReward = (
            cast(SecondOrderReward, self._target("reward_network"))
            if self.lagged_reward
            else self.reward_model
        )
        q = reward.value(psi, lam, self.beta, task=batch.task)
        best = q.argmax(-1)
        if self.double_q:  # Double DQN: the online networks pick a*, the lagged ones rate it
            if online_head_in is None:
                with self._online("encoder_network"):
                    online_head_in = op.encode(*obs)[1]
            best = self._online_values(online_head_in, batch).argmax(-1)
        return phi, psi, lam, q.gather(-1, best.unsqueeze(-1)).squeeze(-1), best

    def _target_features(self, obs: list[torch.Tensor], batch_ndim: int) -> torch.Tensor:
        """``phi^-`` of observations ``[*B, n, *obs]`` (the n-step path): ``[*B, n, z]``."""
        lead = obs[0].shape[: batch_ndim + 1]
        phi = self._target("encoder_network")(*(o.flatten(0, batch_ndim) for o in obs))
        return phi.reshape(*lead, phi.shape[-1])

    def _online_values(self, head_in: torch.Tensor, batch: _Batch) -> torch.Tensor:
        """Q [*B, A] of each transition's policy from the online heads (no gradient),
        given their input (``phi``, or the hidden layer)."""
        op = self.value_operator
        with torch.no_grad():
            with self._online("psi_network"):
                psi = self._policy(op.successor_features(head_in), batch)
            lam = None
            if self.has_lambda:
                with self._online("lambda_network"):
                    lam = self._policy(op.second_moments(head_in), batch)
            return self.reward_model.value(psi, lam, self.beta, task=batch.task)

    def _psi_loss(self, head_in, batch: _Batch, targets: _Targets, tensordict):
        """``psi(s, a)`` of the action taken and ``loss_psi``."""
        with self._online("psi_network"):
            features = self.value_operator.successor_features
            psi = self._policy(features(head_in, detach=not self.td_trains_encoder), batch)
            psi = self._pick(psi, batch.taken)
        err = distance_loss(psi, targets.psi, self.loss_function).mean(-1)
        return psi, self._reduce(err, tensordict, batch)

    def _lambda_loss(self, head_in, batch: _Batch, targets: _Targets, tensordict):
        """Packed ``Lambda(s, a)`` and ``loss_lambda``."""
        with self._online("lambda_network"):
            moments = self.value_operator.second_moments
            lam = self._policy(moments(head_in, detach=not self.td_trains_encoder), batch)
            lam = self._pick(lam, batch.taken)
        err = distance_loss(lam, targets.lambda_, self.loss_function).mean(-1)
        return lam, self._reduce(err, tensordict, batch)

    def _q_loss(self, head_in, psi, lam, batch: _Batch, targets: _Targets, tensordict):
        """``loss_q``: TD loss of the implied Q (trains encoder, psi and Lambda heads;
        ``o`` and ``A`` enter as constants)."""
        if not self.td_trains_encoder:  # psi / lam came from a detached input: redo
            op = self.value_operator
            with self._online("psi_network"):
                psi = self._pick(
                    self._policy(op.successor_features(head_in, detach=False), batch),
                    batch.taken,
                )
            if self.has_lambda:
                with self._online("lambda_network"):
                    lam = op.second_moments(head_in, detach=False)
                    lam = self._pick(self._policy(lam, batch), batch.taken)
        reward_params = TensorDict.from_module(self.reward_model)
        with reward_params.detach().to_module(self.reward_model):
            q = self.reward_model.value(psi, lam, self.beta, task=batch.task)
        err = distance_loss(q, targets.q, self.loss_function)
        return self.q_td_weight * self._reduce(err, tensordict, batch)

    def _reward_loss(self, phi_next, batch: _Batch, tensordict):
        """Reward regression on the features of ``s'`` (trains encoder, ``o``, ``A``)."""
        pred, err = _reward_regression(
            self.reward_model, phi_next, batch.reward, self.beta, self.loss_function, batch.task
        )
        if self.terminal == "absorbing":
            # a terminal s' is occupied forever: its reward counts 1 / (1 - gamma) times
            ended = (batch.continuing == 0).squeeze(-1)
            err = torch.where(ended, err / (1.0 - self.gamma), err)
        return pred, self._reduce(err, tensordict, batch)

    def _reconstruction_loss(self, phi, tensordict, batch: _Batch) -> torch.Tensor:
        """``|| s - g(phi(s)) ||^2`` (trains encoder and decoder)."""
        key = self.tensor_keys.reconstruction_target or self.value_operator.observation_keys[0]
        target = tensordict.get(key)
        k = self.reconstruction_batch
        if k is not None and k < batch.reward.numel():  # the first k of the (random) batch
            n = batch.reward.ndim
            recon = self.decoder(phi.flatten(0, n - 1)[:k])
            err = distance_loss(
                recon, target.flatten(0, n - 1)[:k].to(recon.dtype), self.loss_function
            )
            weights = None if batch.weights is None else batch.weights.flatten()[:k]
            sub = tensordict.reshape(-1)[:k]  # for loss masks, if any
            return reduce_loss(self, err.reshape(k, -1).mean(-1), sub, weights)
        recon = self.decoder(phi)
        err = distance_loss(recon, target.to(recon.dtype), self.loss_function)
        return self._reduce(err.reshape(*batch.reward.shape, -1).mean(-1), tensordict, batch)

    def _priority_and_diagnostics(self, tensordict, out, psi, lam, reward_pred, batch, targets):
        """Writes the priority (squared TD error of the implied Q) and, with
        ``diagnostics``, the detached monitoring values into ``out``."""
        q = self.reward_model.value(psi, lam, self.beta, task=batch.task)
        td_error = (q - targets.q).pow(2)
        tensordict.set(self.tensor_keys.priority, td_error.unsqueeze(-1), inplace=True)
        if not self.diagnostics:
            return
        out["td_error"] = td_error.mean()
        out["td_error_psi"] = (psi - targets.psi).abs().mean()
        if lam is not None:
            out["td_error_lambda"] = (lam - targets.lambda_).abs().mean()
            out["lambda_trace"] = packed_diagonal(lam).sum(-1).mean()
        out["reward_error"] = (reward_pred - batch.reward).abs().mean()
        out["psi_norm"] = psi.norm(dim=-1).mean()


def _check_flags(**flags) -> None:
    for name, flag in flags.items():
        if not isinstance(flag, bool):
            raise TypeError(f"{name} must be a bool, got {flag!r}")


def _check_combinations(
    q_n_step: bool,
    sf_n_step: bool,
    q_td_weight: float,
    sf_td_weight: float,
    terminal: str,
    freeze_encoder: bool,
    td_trains_encoder: bool,
) -> None:
    """The options of :class:`SecondOrderSFLoss` that do not go together."""
    if q_n_step and q_td_weight == 0:
        raise ValueError("q_n_step=True needs q_td_weight > 0: only loss_q uses the n-step returns")
    if sf_td_weight == 0 and q_td_weight == 0:
        raise ValueError(
            "sf_td_weight=0 needs q_td_weight > 0: without loss_psi / loss_lambda only "
            "loss_q trains the psi and Lambda heads"
        )
    for name, flag, what in (
        ("q_n_step", q_n_step, "reward"),
        ("sf_n_step", sf_n_step, "cumulant"),
    ):
        if flag and terminal == "absorbing":
            raise ValueError(
                f"{name}=True needs terminal='stop': an absorbing terminal inside the n-step "
                f"window would repeat its {what} forever, which NStepReturns does not sum"
            )
    if freeze_encoder and td_trains_encoder:
        raise ValueError(
            "freeze_encoder=True and td_trains_encoder=True contradict each other: a frozen "
            "encoder is trained by no loss"
        )


def _check_reconstruction_batch(reconstruction_batch: int | None, reduction: str) -> None:
    if reconstruction_batch is None:
        return
    if not is_int(reconstruction_batch):
        raise TypeError(
            f"reconstruction_batch must be None or an int >= 1, got {reconstruction_batch!r}"
        )
    if reconstruction_batch < 1:
        raise ValueError(
            f"reconstruction_batch must be None (the whole batch) or an int >= 1, got "
            f"{reconstruction_batch}"
        )
    if reduction not in ("mean", "sum"):
        raise ValueError(
            f"reconstruction_batch={reconstruction_batch} needs reduction 'mean' or "
            f"'sum' (a subsample has no per-sample reconstruction loss for the rest), "
            f"got reduction={reduction!r}; hint: reconstruction_batch=None"
        )


def _policy_table(policy_of_task: Sequence[int] | None, op: SFValueOperator) -> torch.Tensor | None:
    """``policy_of_task`` as an int64 tensor, checked against the operator's policies and
    reward rows."""
    if policy_of_task is None:
        return None
    rows = op.reward.num_tasks
    if op.num_policies is None or len(policy_of_task) != rows:
        raise ValueError(
            f"policy_of_task needs a multi-task operator (num_policies) with one entry "
            f"per reward row ({rows}), got {len(policy_of_task)} entries for "
            f"num_policies={op.num_policies}"
        )
    table = torch.as_tensor(list(policy_of_task))
    return task_index(table, op.num_policies, key="policy_of_task", what="policies")


# what NStepReturns writes beside the observations (q_n_step)
_N_STEP_ENTRIES = ("reward", "terminated", "steps")


def _check_q_td_weight(q_td_weight: float) -> float:
    """``q_td_weight`` as a float >= 0 (a bool or nan is refused)."""
    if isinstance(q_td_weight, bool) or not isinstance(q_td_weight, (int, float)):
        raise TypeError(f"q_td_weight must be a number >= 0, got {q_td_weight!r}")
    if not q_td_weight >= 0:  # also rejects nan
        raise ValueError(f"q_td_weight must be a number >= 0, got {q_td_weight}")
    return float(q_td_weight)


def _cat_batch(first: torch.Tensor, second: torch.Tensor, batch_ndim: int) -> torch.Tensor:
    """Flattens the batch dims of two tensors and concatenates them."""
    return torch.cat([first.flatten(0, batch_ndim - 1), second.flatten(0, batch_ndim - 1)])


def _split_batch(both: torch.Tensor, batch_shape: torch.Size):
    """Inverse of :func:`_cat_batch` for the encoder output."""
    first, second = both.chunk(2)
    return first.reshape(*batch_shape, -1), second.reshape(*batch_shape, -1)
