site_name: shepherd2d
site_description: A physics-based 2D swarm-shepherding testbed and the neuro-evolved drive/collect/rest selector of Debie et al. 2021
docs_dir: docs
site_dir: site
# MkDocs-Material: wide tables and code blocks scroll sideways inside their own box instead
# of being cut at the column's edge (tests/test_docs.py and tools/docs_browser_check.py
# check that).  No web fonts and no CDN: the site must build and read offline.
theme:
  name: material
  font: false
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.integrate       # the page's contents in the left column: more width for tables
    - search.highlight
  palette:
    - scheme: default
      primary: teal
extra_css:
  - css/extra.css
strict: true
hooks:
  - tools/docs_hooks.py   # repo images into the site; the CLI reference from the parsers
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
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
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Install and set-up: install.md
  - Running episodes: episodes.md
  - Rendering and the live window: rendering.md
  - Python API: api.md
  - Gymnasium, PettingZoo and your own policy: envs.md
  - Evolving a policy: evolve.md
  - Reproducing the paper: reproducing.md
  - Many cores and clusters: cluster.md
  - Performance: performance.md
  - Errors: errors.md
  - Design: design.md
  - The model:
      - The model: MODEL.md
      - Obstacles and the route: model/obstacles.md
      - Physics: model/physics.md
      - Noise calibration: model/calibration.md
  - Results:
      - Results: RESULTS.md
      - "The results folder": results/README.md
      - "Study: the first study (2026-12-13)": studies/first-study.md
      - "Study: the GA under the selection protocol (2026-12-14)": studies/ga-protocol.md
      - "Study: protocol, first version (2026-12-17)": studies/protocol-v1.md
      - "Study: protocol, second version (2026-12-21)": studies/protocol-v2.md
      - "Experiment: sensitivity to the open readings": experiments/sensitivity.md
      - "Experiment: perception noise": experiments/perception.md
      - "Experiment: obstacles": experiments/obstacles.md
      - "Experiment: several dogs": experiments/teams.md
      - "Experiment: the learner ladder": experiments/learners.md
      - "Experiment: the learned dog": experiments/learned-dog.md
  - Reference:
      - CLI reference: reference/cli.md
      - "API: shepherd2d": reference/api/shepherd2d.md
      - "API: policies": reference/api/policies.md
      - "API: evolve": reference/api/evolve.md
  - Changelog: changelog.md
