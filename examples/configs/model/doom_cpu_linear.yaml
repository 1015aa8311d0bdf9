# Small linear SF for Doom on a CPU (preset=cpu model=doom_cpu_linear): z = 64 (2x the second-order z, as in the paper).
name: linear
beta: 0.0
feature_dim: 64
z_factor: 2
conv_strides: dqn
