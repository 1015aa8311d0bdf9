"""torchrl-sosf: Second-Order Rewards for Successor Features on TorchRL."""

__version__ = "0.1.0"
