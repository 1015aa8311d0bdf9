"""TensorDict modules: the second-order reward, packed Lambda helpers, the SF value operator, GPI."""

from torchrl_sosf.modules.conv import (
    PixelDecoder,
    PixelEncoder,
    PixelReplayTransform,
    make_sf_conv,
    parameter_breakdown,
)
from torchrl_sosf.modules.exploration import (
    LambdaNoiseExploration,
    VarianceBonusExploration,
    occupancy_covariance,
)
from torchrl_sosf.modules.ez_greedy import EzGreedyModule
from torchrl_sosf.modules.feature_norm import FEATURE_NORMS, FeatureNorm
from torchrl_sosf.modules.gpi import GPIPolicy
from torchrl_sosf.modules.keys import SFKeys
from torchrl_sosf.modules.models import (
    count_parameters,
    make_sf_mlp,
    mlp_head,
    sf_operator_from_encoder,
)
from torchrl_sosf.modules.packed import (
    feature_dim_from_packed,
    pack_symmetric,
    packed_diagonal,
    packed_outer,
    packed_size,
    packed_trace,
    packed_trace_weights,
    unpack_symmetric,
)
from torchrl_sosf.modules.reward import SecondOrderReward
from torchrl_sosf.modules.subpixel import SubPixelConvTranspose2d
from torchrl_sosf.modules.value_operator import GreedyQValueModule, SFValueOperator

__all__ = [
    "SecondOrderReward",
    "SFValueOperator",
    "GPIPolicy",
    "SFKeys",
    "GreedyQValueModule",
    "make_sf_mlp",
    "sf_operator_from_encoder",
    "make_sf_conv",
    "PixelEncoder",
    "PixelDecoder",
    "SubPixelConvTranspose2d",
    "PixelReplayTransform",
    "parameter_breakdown",
    "mlp_head",
    "count_parameters",
    "packed_size",
    "feature_dim_from_packed",
    "pack_symmetric",
    "unpack_symmetric",
    "packed_outer",
    "packed_trace",
    "packed_trace_weights",
    "packed_diagonal",
    "LambdaNoiseExploration",
    "VarianceBonusExploration",
    "occupancy_covariance",
    "EzGreedyModule",
    "FeatureNorm",
    "FEATURE_NORMS",
]
