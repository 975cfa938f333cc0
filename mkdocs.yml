site_name: torch-esn
site_description: Differentiable, batched echo state networks for PyTorch, with mixtures of readouts and reinforcement-learning critics
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: indigo
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # the docstrings name several parameters per line ("low, high: …")
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The core: core.md
      - Mixture of readouts: mixture.md
      - Online readouts and NG-RC: online.md
      - Hyperparameter search: search.md
      - Environments: environments.md
      - Critics and trainers: critics-and-trainers.md
      - Memory for RL libraries: memory.md
      - Chapter 6: chapter6.md
      - Analysis: analysis.md
      - Time series: timeseries.md
      - Performance: performance.md
      - Reproducibility: reproducibility.md
  - Results: results.md
  - Gallery: gallery.md
  - API reference:
      - torch_esn: api/torch_esn.md
      - rl.envs: api/rl-envs.md
      - rl.critics: api/rl-critics.md
      - rl.trainers: api/rl-trainers.md
      - rl.wrappers and rl.agents: api/rl-wrappers.md
      - rl.analysis: api/rl-analysis.md
      - rl.metrics: api/rl-metrics.md
      - rl.optimal: api/rl-optimal.md
      - rl.schedules: api/rl-schedules.md
      - rl.streams: api/rl-streams.md
      - rl.plots: api/rl-plots.md
      - timeseries: api/timeseries.md
