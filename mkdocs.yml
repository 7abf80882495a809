site_name: aerobat_drake
site_description: A Drake model of the Aerobat, a bat-inspired morphing-wing flapping robot, and the controllers that bank it
docs_dir: docs
strict: true
validation:
  anchors: warn          # a link to a heading that is not there fails the strict build

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

# The diagrams' renderings (diagrams/*.svg, written and checked by aerobat-render-diagrams) are served from
# where the program writes them, not copied into docs/.
hooks:
  - docs/hooks.py
exclude_docs: |
  /hooks.py

extra_css:
  - stylesheets/extra.css

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  # The home page and the results page include the README's sections (its <!-- --8<-- [start:NAME] -->
  # markers), and the tutorial its script, so that there is one copy of each.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
      dedent_subsections: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [., scripts]
          options:
            docstring_style: google
            # The docstrings give units and frames in prose, not types: a parameter without a type is the
            # project's style, not a defect. A documented parameter that is not in the signature is one.
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - The model: model.md
  - Results against the paper: results.md
  - Studies:
      - Does it fly?: does_it_fly.md
      - Throttle: throttle.md
      - The cascade: cascade.md
      - Σ_Aero against a panel method: aero_validation.md
      - Following a path: paths.md
      - Flying on sensors: sensors.md
      - Robustness campaigns: campaigns.md
      - Performance: performance.md
  - Tests: tests.md
  - Layout: layout.md
  - API reference:
      - api/index.md
      - Top level: api/top_level.md
      - robot: api/robot.md
      - aero: api/aero.md
      - flight: api/flight.md
      - sensing: api/sensing.md
      - control: api/control.md
      - outputs: api/outputs.md
      - studies: api/studies.md
