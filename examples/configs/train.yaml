# Train an SF model. Defaults follow Appendix D of the paper (Axes).
#   python examples/train.py model=linear env.variant=easy seed=1
defaults:
  - train_schema
  # the learning set-up: sf_dqn (the SF losses + a Double-DQN TD loss on the implied Q,
  # L2-normalised phi) or paper (Section 3.2's routing); torchrl_sosf.experiments.config.LOSS_SETUPS.
  # Before env: an env may pick its own (env=reacher: paper)
  - loss: sf_dqn
  - env: axes
  - model: second_order
  - _self_
  # no train.log from Hydra (the run writes its own into its folder) and no .hydra/:
  # a failed command leaves no folder behind (config.yaml holds the resolved config)
  - override hydra/job_logging: none

hydra:
  output_subdir: null
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_train_${env.name}-${env.variant}_${model.name}_seed${seed}
  job:
    chdir: false
  # --help lists this script's groups only (Hydra's own lists every folder and schema node)
  help:
    template: |-
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${sosf_config_groups:train}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
