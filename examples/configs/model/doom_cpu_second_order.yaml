# Small second-order SF for Doom on a CPU (preset=cpu): same conv stacks, z = 32.
name: second_order
beta: 1.0
feature_dim: 32
z_factor: 2
conv_strides: dqn
