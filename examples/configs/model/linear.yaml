# Linear SF baseline: the same code with beta = 0 and z = 24 (Section 4.2).
name: linear
beta: 0.0
feature_dim: 24
