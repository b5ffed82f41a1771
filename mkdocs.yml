# The documentation site: `python -m mkdocs build --strict` (or `serve`) from the repository root,
# with `pip install -e ".[docs]"`. tests/test_docs.py builds it in the test suite.
site_name: possjax
site_description: Possibilistic reinforcement learning in JAX
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: false
            heading_level: 3
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true

# The run logs of the reproduction (reports/runs/) are data, not pages; a run still going there changes its files
# while the site is built.
exclude_docs: |
  /reports/runs/

not_in_nav: |
  /reports/summary.md
  /reports/*/*.md

validation:
  omitted_files: warn

  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guides:
      - Command line and config: guides/cli.md
      - Python API: guides/python-api.md
      - Keep and run a trained policy: guides/policies.md
      - Sweeps: guides/sweeps.md
      - Tuning: guides/tuning.md
      - Resume and its guarantees: guides/resume.md
      - Loggers: guides/loggers.md
      - Launchers and Slurm: guides/launchers.md
  - The thesis:
      - Reproducing the thesis: guides/reproducing.md
      - The thesis as its code ran: guides/thesis-code.md
      - Beyond the thesis: guides/beyond.md
      - Deep exploration on DeepSea: guides/exploration.md
      - Lost seeds on Hopper: guides/hopper-collapse.md
      - The reproduction report: reports/README.md
      - Collapse figures: reports/collapse/README.md
  - Inside possjax:
      - Architecture: architecture.md
      - MuJoCo speed on CPU: guides/mujoco-speed.md
      - Adding an environment: guides/adding-an-environment.md
      - Adding an algorithm: guides/adding-an-algorithm.md
      - Contributing: contributing.md
  - API reference:
      - reference/index.md
      - Training: reference/training.md
      - Agents: reference/agents.md
      - Environments: reference/envs.md
      - Possibility calculus: reference/possibility.md
      - Checkpoints and run directories: reference/checkpoint.md
      - Loggers and records: reference/loggers.md
      - Sweeps: reference/sweep.md
      - Devices and CPU: reference/devices.md
      - Building blocks: reference/building-blocks.md
      - Experiments: reference/experiments.md
