site_name: rltorch
site_description: Reinforcement learning for robot control with function approximators, on TorchRL
repo_name: rltorch
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.inlinehilite
  - pymdownx.details
  - pymdownx.snippets:  # README.md sections shared with the site (one source): intro, commands, headline
      base_path: [.]
      check_paths: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Parts:
      - Environments: environments.md
      - Approximators: approximators.md
      - Algorithms: algorithms.md
      - Training runs and configs: training.md
      - Logging: logging.md
      - Reliability and resume: reliability.md
      - Distributed collection: distributed.md
  - Results:
      - The lectures' results: lectures.md
      - Averaging RL: averaging.md
      - The actor-critic demos: actor-critic-demos.md
      - Fetch and HER: fetch.md
      - Benchmarks: benchmarks.md
  - Contributing:
      - Code layout: layout.md
  - API reference:
      - api/index.md
      - api/foundation.md
      - api/envs.md
      - api/approximators.md
      - api/exploration.md
      - api/objectives.md
      - api/models.md
      - api/planning.md
      - api/learning.md
      - api/lectures.md
      - api/algorithms.md
      - api/training.md
      - api/report.md
      - api/plots.md
