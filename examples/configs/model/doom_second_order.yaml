# Second-order SF on Doom (Appendix D.3): z = 256, 2-layer conv encoder
# (16, 8x8), (32, 4x4), decoder (16, 4x4), (12, 8x8). With z_factor 8 (Lambda/psi
# hidden width 2,048) it has 282.7M parameters (paper: 276M), 97% in the Lambda
# head (2,048 x 4 x 32,896 output weights).
name: second_order
beta: 1.0
feature_dim: 256
z_factor: 8
conv_strides: dqn
