# Train an SF model on Doom (Appendix C.3 / D.3) with the same loop as train.py.
#   python examples/train_doom.py                                   # preset=cpu, second-order
#   python examples/train_doom.py preset=cpu model=doom_cpu_linear  # small linear baseline
#   python examples/train_doom.py preset=paper                      # paper sizes, GPU
#   python examples/train_doom.py preset=paper model=doom_linear
# The presets (cpu, paper) are preset/cpu.yaml and preset/paper.yaml; each picks a
# default model (doom_cpu_second_order / doom_second_order) that model=... overrides.
defaults:
  - train_schema
  - env: doom
  - model: doom_cpu_second_order
  - _self_
  - preset: cpu
  # no train.log from Hydra (the run writes its own into its folder) and no .hydra/:
  # a failed command leaves no folder behind (config.yaml holds the resolved config)
  - override hydra/job_logging: none

hydra:
  output_subdir: null
  run:
    dir: runs/${now:%Y%m%d-%H%M%S}_train_doom_${model.name}_z${model.feature_dim}_seed${seed}
  job:
    chdir: false
  # --help lists this script's groups only (Hydra's own lists every folder and schema node)
  help:
    template: |-
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${sosf_config_groups:train_doom}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
