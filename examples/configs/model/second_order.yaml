# Second-order SF (Appendix D.1): beta = 1, z = 8.
name: second_order
beta: 1.0
feature_dim: 8
