site_name: mtrlx
site_description: Multi-task RL with deep generative models in colour grid worlds (VAE + RBM, Jacobian exploration)
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py
  gen_api.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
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
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            merge_init_into_class: true
            extensions:
              - docs/hooks.py:RolesToRefs
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - README: readme.md
  - Quickstart: quickstart.md
  - Commands, Python API and files: reference.md
  - Worlds: worlds.md
  - Agents: agents.md
  - Models and plugins: models.md
  - Planning: planning.md
  - Experiments and clusters: experiments.md
  - Statistics: statistics.md
  - Differences from the paper: paper.md
  - Results: results.md
  - Learned baselines: learned.md
  - VariBAD: varibad.md
  - Right off the generator: robustness.md
  - Worlds beyond the paper: scale.md
  - Generalisation: generalisation.md
  - API reference:
      - api/mtrlx.md
      - api/worlds.md
      - api/env.md
      - api/data.md
      - api/models.md
      - api/planning.md
      - api/agents.md
      - api/learned.md
      - api/evaluate.md
      - api/analysis.md
      - api/experiments.md
      - api/cli.md
