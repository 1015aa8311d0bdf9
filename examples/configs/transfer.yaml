# Transfer (Appendix E): load a trained model, switch to the test goals, re-learn
# only o and A with twice the learning rate, re-anneal epsilon 1 -> 0.1 over 200k.
#   python examples/transfer.py transfer.checkpoint=runs/<train run>/checkpoint.pt
defaults:
  - train_schema
  - env: axes
  - model: second_order
  - _self_

mode: transfer
env:
  goals: test
exploration:
  eps_init: 1.0
  eps_end: 0.1
  annealing_frames: 200000
collector:
  total_frames: 250000

hydra:
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_transfer_${env.name}-${env.variant}_seed${seed}
  job:
    chdir: false
