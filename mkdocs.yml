# Documentation site: `mkdocs build --strict` (CI) or `mkdocs serve` (local preview).
# Install with `pip install -c constraints.txt -e '.[docs]'`.
site_name: torchrl-sosf
site_description: Second-Order Rewards for Successor Features, as TorchRL modules, a loss and environments
repo_name: torchrl-sosf
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]  # `--8<-- "CHANGELOG.md"` includes files of the repository root
      check_paths: true  # a missing included file fails the build

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            docstring_options:
              warn_missing_types: false  # types live in the signatures' annotations
              warn_unknown_params: true  # a documented argument that does not exist fails

validation:
  omitted_files: info  # pages outside the nav (e.g. new results folders) do not fail the build
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# New pages: add them here (a page not listed still builds, but is not in the menu).
#   docs/exploration.md        -> "Concepts" section
#   docs/scaling.md            -> "Concepts" section
#   docs/results/lambda/...    -> "Results" section
#   docs/results/reacher/...   -> "Results" section
nav:
  - Home: index.md
  - Getting started:
      - Install: install.md
      - Quick start: quickstart.md
      - "Tutorial: DQN to second-order SF": tutorial_dqn_to_sf.md
      - TorchRL Trainer: trainer.md
  - Concepts:
      - Concepts and conventions: concepts.md
      - Exploration with Lambda: exploration.md
      - Transfer to new goals: transfer.md
      - "Runs that survive, runs that scale": scaling.md
  - Environments:
      - Axes: envs/axes.md
      - Reacher: envs/reacher.md
      - Doom and custom WADs: envs/doom.md
  - Results:
      - results/index.md
      - Axes: results/axes/README.md
      - Axes table: results/axes/results.md
      - Reacher: results/reacher/README.md
      - Reacher table: results/reacher/results.md
      - "Reacher table, paper-literal": results/reacher/paper_literal/results.md
      - Lambda (Figures 5 and 6): results/lambda/README.md
      - Doom: results/doom/README.md
      - GPI (multi-task SFs): results/gpi/README.md
      - Transfer (frames to the test goals): results/transfer/README.md
      - Benchmarks: benchmarks.md
  - API reference:
      - api/index.md
      - Modules: api/modules.md
      - Objectives: api/objectives.md
      - Environments: api/envs.md
      - Replay data: api/data.md
      - Experiments: api/experiments.md
  - FAQ and limitations:
      - FAQ: faq.md
      - Known limitations: limitations.md
  - Changelog: changelog.md
