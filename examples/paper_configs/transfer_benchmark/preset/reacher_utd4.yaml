# @package _global_
# Reacher at 4 updates per 8 frames (preset=reacher's 1 per 8, x4) in the transfer runs and
# in the SF model trained from scratch alike, so that the ratio compares equal updates per
# frame; the transfer runs start at epsilon 0.2 (the source's policy already acts) with the
# training learning rate (transfer.lr_factor 1). The source is preset=reacher's (same
# train_* settings: its runs are reused). docs/results/transfer/README.md, Reacher-hard.
defaults:
  - reacher
  - _self_
output_dir: runs/transfer_benchmark_reacher_utd4
transfer_frames: 60000
scratch_frames: 100000
eval_interval: 5000
transfer_overrides:
  exploration.eps_init: 0.2
  transfer.lr_factor: 1.0
  optim.updates_per_batch: 256
scratch_overrides:
  hard:
    optim.updates_per_batch: 256
  easy:
    model.num_policies: 8
    optim.updates_per_batch: 256
