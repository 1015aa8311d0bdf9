"""Factories for the paper's networks (Appendix D)."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torch import nn

from torchrl_sosf._validation import check_choice, check_int, is_int
from torchrl_sosf.modules.feature_norm import FeatureNorm
from torchrl_sosf.modules.packed import packed_size
from torchrl_sosf.modules.reward import SecondOrderReward
from torchrl_sosf.modules.value_operator import SFValueOperator

__all__ = ["make_sf_mlp", "sf_operator_from_encoder", "mlp_head", "count_parameters", "ACTIVATIONS"]

ACTIVATIONS: dict[str, type[nn.Module] | None] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "elu": nn.ELU,
    "none": None,
}


def _activation(name: str | None, field: str) -> nn.Module | None:
    cls = ACTIVATIONS[check_choice(field, "none" if name is None else name, ACTIVATIONS)]
    return None if cls is None else cls()


def mlp_head(
    in_features: int,
    out_features: int,
    hidden_features: int,
    num_hidden: int = 2,
    activation: str = "relu",
) -> nn.Sequential:
    """``num_hidden`` hidden layers of width ``hidden_features``, then a linear output.

    Examples:
        >>> mlp_head(8, 32, 16)
        Sequential(
          (0): Linear(in_features=8, out_features=16, bias=True)
          (1): ReLU()
          (2): Linear(in_features=16, out_features=16, bias=True)
          (3): ReLU()
          (4): Linear(in_features=16, out_features=32, bias=True)
        )
    """
    layers: list[nn.Module] = []
    width = in_features
    for _ in range(num_hidden):
        layers.append(nn.Linear(width, hidden_features))
        act = _activation(activation, "head_activation")
        if act is not None:
            layers.append(act)
        width = hidden_features
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


def make_sf_mlp(
    observation_dim: int,
    num_actions: int,
    *,
    feature_dim: int,
    beta: float = 1.0,
    z_factor: int = 2,
    num_hidden: int = 2,
    rank: int | None = None,
    encoder_activation: str | None = "relu",
    encoder_hidden: int = 0,
    phi_norm: str = "none",
    head_activation: str = "relu",
    reconstruction: bool = True,
    in_keys: Sequence[NestedKey] = ("observation",),
    action_space: str = "one-hot",
    num_policies: int | None = None,
) -> SFValueOperator:
    """The paper's MLP successor-feature model for vector observations.

    Appendix D: a one-layer encoder ``Linear(obs, z)`` (the deliberately weak
    encoder of Section 4), a one-layer decoder ``Linear(z, obs)``, and psi and
    Lambda pathways with ``num_hidden`` shared hidden layers of width
    ``z_factor * z`` and one output block per action. The Lambda head outputs the
    packed upper triangle (``z(z+1)/2`` per action) and is not built when
    ``beta == 0``.

    Args:
        observation_dim: size of the (flat) observation.
        num_actions: number of discrete actions.

    Keyword Args:
        feature_dim: ``z`` (paper: 8 second-order, 24 linear on Axes and Reacher).
        beta: ``1`` for the second-order model, ``0`` for the linear SF baseline.
        z_factor: width multiplier of the psi / Lambda hidden layers.
        num_hidden: hidden layers in the psi / Lambda pathways.
        rank: inner dimension of ``A = L R^T`` (``None``: ``rank = z``).
        encoder_activation: non-linearity on ``phi`` (``"relu"``, ``"tanh"``,
            ``"elu"`` or ``"none"``).
        encoder_hidden: width of one ReLU hidden layer in the encoder,
            ``Linear(obs, h) -> ReLU -> Linear(h, z)`` (Appendix D's first reading:
            "one hidden layer with an embedding size equal to double the raw state
            size"); ``0`` (default) keeps the one-layer encoder ``Linear(obs, z)``.
        phi_norm: a :class:`~torchrl_sosf.modules.FeatureNorm` after the encoder's
            activation (``"l2"``, ``"layer_norm"``; ``"none"``, the default, is the
            paper's).
        head_activation: non-linearity of the pathways' hidden layers.
        reconstruction: build the decoder (reconstruction loss).
        num_policies: ``P`` policies (one per task, for GPI): the heads output
            ``P`` blocks and the reward has ``num_tasks=P`` rows; ``None`` (default)
            is the single-task model.

    Examples:
        >>> op = make_sf_mlp(4, 4, feature_dim=8, beta=1.0)
        >>> count_parameters(op) > 0
        True
        >>> make_sf_mlp(4, 4, feature_dim=24, beta=0.0).lambda_head is None
        True
        >>> make_sf_mlp(4, 4, feature_dim=8, num_policies=3).psi_head[-1].out_features
        96
        >>> make_sf_mlp(4, 4, feature_dim=8, phi_norm="l2").encoder
        Sequential(
          (0): Linear(in_features=4, out_features=8, bias=True)
          (1): ReLU()
          (2): FeatureNorm('l2')
        )
    """
    observation_dim = check_int("observation_dim", observation_dim, 1)
    num_actions = check_int("num_actions", num_actions, 1)
    z = check_int("feature_dim (z)", feature_dim, 1)
    z_factor = check_int("z_factor", z_factor, 1)
    num_hidden = check_int("num_hidden", num_hidden, 0)
    hidden = z_factor * z

    encoder_hidden = check_int("encoder_hidden", encoder_hidden, 0)
    if encoder_hidden:
        encoder_layers: list[nn.Module] = [
            nn.Linear(observation_dim, encoder_hidden),
            nn.ReLU(),
            nn.Linear(encoder_hidden, z),
        ]
    else:
        encoder_layers = [nn.Linear(observation_dim, z)]
    act = _activation(encoder_activation, "encoder_activation")
    if act is not None:
        encoder_layers.append(act)
    if phi_norm != "none":
        encoder_layers.append(FeatureNorm(phi_norm, z))
    encoder = nn.Sequential(*encoder_layers)
    decoder = nn.Linear(z, observation_dim) if reconstruction else None
    return sf_operator_from_encoder(
        encoder,
        decoder,
        feature_dim=z,
        num_actions=num_actions,
        beta=beta,
        hidden_features=hidden,
        num_hidden=num_hidden,
        rank=rank,
        head_activation=head_activation,
        in_keys=in_keys,
        action_space=action_space,
        num_policies=num_policies,
    )


def sf_operator_from_encoder(
    encoder: nn.Module,
    decoder: nn.Module | None,
    *,
    feature_dim: int,
    num_actions: int,
    beta: float,
    hidden_features: int,
    num_hidden: int = 2,
    rank: int | None = None,
    head_activation: str = "relu",
    in_keys: Sequence[NestedKey] = ("observation",),
    action_space: str = "one-hot",
    num_policies: int | None = None,
    head_input: str = "phi",
) -> SFValueOperator:
    """The paper's psi / Lambda pathways and reward model around any encoder.

    Both pathways have ``num_hidden`` shared hidden layers of width
    ``hidden_features`` and one output block per action (per policy and action
    with ``num_policies=P``, whose reward then has ``P`` rows); the Lambda pathway
    outputs the packed upper triangle and is not built when ``beta == 0``. They
    read ``phi`` (``head_input="phi"``) or the encoder's layer before it
    (``"hidden"``: its width is the encoder's ``hidden_width``; see
    :class:`SFValueOperator`).

    Examples:
        >>> op = sf_operator_from_encoder(
        ...     nn.Linear(5, 3), None, feature_dim=3, num_actions=2, beta=1.0, hidden_features=6
        ... )
        >>> op.lambda_head[-1].out_features  # 2 actions x 3 * 4 / 2 packed entries
        12
    """
    z = feature_dim
    blocks = num_actions * (
        1 if num_policies is None else check_int("num_policies", num_policies, 1)
    )
    width = z
    if head_input == "hidden":
        width = getattr(encoder, "hidden_width", None)
        if not is_int(width):
            raise ValueError(
                "head_input='hidden' needs an encoder with a hidden_width (the width of "
                f"the layer before phi, as PixelEncoder's); {type(encoder).__name__} has none"
            )
    psi_head = mlp_head(width, blocks * z, hidden_features, num_hidden, head_activation)
    lambda_head = (
        mlp_head(width, blocks * packed_size(z), hidden_features, num_hidden, head_activation)
        if beta != 0
        else None
    )
    return SFValueOperator(
        encoder=encoder,
        psi_head=psi_head,
        lambda_head=lambda_head,
        reward=SecondOrderReward(z, rank=rank, num_tasks=num_policies),
        num_actions=num_actions,
        beta=beta,
        decoder=decoder,
        in_keys=in_keys,
        action_space=action_space,
        num_policies=num_policies,
        head_input=head_input,
    )


def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters of ``module``.

    For an :class:`SFValueOperator` with ``beta == 0`` the ``L``/``R`` factors of
    ``A`` are not counted (they never affect the linear model).

    Examples:
        >>> count_parameters(nn.Linear(3, 2))
        8
    """
    params = {id(p): p for p in module.parameters()}
    if isinstance(module, SFValueOperator):
        if module.beta == 0:
            params.pop(id(module.reward.L), None)
            params.pop(id(module.reward.R), None)
    return sum(p.numel() for p in params.values())
