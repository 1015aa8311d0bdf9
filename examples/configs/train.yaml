# Train an SF model. Defaults follow Appendix D of the paper (Axes).
#   python examples/train.py model=linear env.variant=easy seed=1
defaults:
  - train_schema
  - env: axes
  - model: second_order
  - _self_

hydra:
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_train_${env.name}-${env.variant}_${model.name}_seed${seed}
  job:
    chdir: false
