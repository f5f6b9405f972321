site_name: shepherd2d
site_description: A physics-based 2D swarm-shepherding testbed and the neuro-evolved drive/collect/rest selector of Debie et al. 2021
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
strict: true
hooks:
  - tools/docs_hooks.py   # repo images into the site; the CLI reference from the parsers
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
  - The model: MODEL.md
  - Results: RESULTS.md
  - CLI reference: reference/cli.md
