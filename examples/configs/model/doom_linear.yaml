# Linear SF on Doom (Appendix D.3): z = 512, beta = 0, 3-layer conv encoder
# (32, 8x8), (64, 4x4), (64, 3x3), 5-layer transposed-conv decoder. 31.5M parameters
# with DQN strides (4, 2, 1); conv_strides=one gives 359M (paper: 343M; z_factor 4: 341M).
name: linear
beta: 0.0
feature_dim: 512
z_factor: 8
conv_strides: dqn
