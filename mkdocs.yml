# The vilam-viz manual: `make docs` builds it strictly (warnings, broken links and anchors fail).
# MkDocs + Material + mkdocstrings: why these, and how the generated pages work, is in
# docs/development.md ("The documentation site").
site_name: vilam-viz
site_description: ViLAM attention maps for social robot navigation, made inspectable in Rerun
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

# Broken links, anchors and nav entries are warnings here, and warnings fail under --strict.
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

exclude_docs: |
  /hooks/
  /sweeps/

hooks:
  - docs/hooks/generate.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.inlinehilite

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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2

# Data-flow order: recordings and the simulator feed the models, the VLM target and the planner;
# distillation trains the student; replay and evaluation run everything; then the reference.
nav:
  - Home: index.md
  - Install: install.md
  - Architecture: architecture.md
  - Stages:
      - Recordings: recordings.md
      - Simulator: simulator.md
      - Attention models: models.md
      - VLM target: vlm.md
      - Planner: planner.md
      - Distillation: distillation.md
      - Replay and viewer: replay.md
      - Metrics: metrics.md
      - Closed-loop evaluation: evaluation.md
      - Scaling out: scaling.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - Method (choices the paper left open): method.md
  - Reference:
      - Output layout: output.md
      - Configuration: configuration.md
      - CLI reference: cli.md
      - Python API:
          - api/index.md
          - Recordings: api/recording.md
          - Simulator: api/sim.md
          - Models: api/models.md
          - VLM target: api/vlm.md
          - Planner: api/planning.md
          - Training: api/train.md
          - Metrics: api/metrics.md
          - Replay: api/replay.md
          - Evaluation: api/evaluate.md
          - Visualisation: api/viz.md
          - Figures: api/figures.md
          - Shared: api/shared.md
  - Development: development.md
