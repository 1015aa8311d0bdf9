# Transfer: load a trained model, switch to the test goals, re-learn what transfer.mode
# says with twice the learning rate, re-anneal epsilon 1 -> 0.1 over 200k (Appendix E).
#   python examples/transfer.py transfer.checkpoint=runs/<train run>/checkpoint.pt
#   python examples/transfer.py transfer.checkpoint=... transfer.mode=reward   # Appendix E
defaults:
  - train_schema
  # the learning set-up of transfer.mode=sf / finetune (their psi / Lambda / Q TD losses);
  # transfer.mode=reward uses only loss.loss_function
  - loss: sf_dqn
  - env: axes
  - model: second_order
  - _self_
  # no train.log from Hydra (the run writes its own into its folder) and no .hydra/:
  # a failed command leaves no folder behind (config.yaml holds the resolved config)
  - override hydra/job_logging: none

mode: transfer
transfer:
  # finetune: every parameter from the checkpoint (the fastest to the Axes-hard test goals,
  # docs/results/transfer); reward: Appendix E (o and A only); sf: o, A, psi, Lambda
  mode: finetune
env:
  goals: test
exploration:
  eps_init: 1.0
  eps_end: 0.1
  annealing_frames: 200000
collector:
  total_frames: 250000

hydra:
  output_subdir: null
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_transfer_${env.name}-${env.variant}_seed${seed}
  job:
    chdir: false
  # --help lists this script's groups only (Hydra's own lists every folder and schema node)
  help:
    template: |-
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${sosf_config_groups:transfer}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
