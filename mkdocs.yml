site_name: vict-mc
site_description: The VICT vehicle-track model of Zhai & Cai (1997) as a batched Monte-Carlo framework
repo_name: vict-mc
docs_dir: docs
site_dir: site
strict: true
# the build-time page generator is not a page
exclude_docs: |
  gen_pages.py

theme:
  name: material
  font: false   # the system's fonts: no web fonts fetched when a page is viewed (the site works offline)
  features:
    - navigation.sections
    - content.code.copy

# Every page must be reachable and every link must resolve: the build runs with --strict.
validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - One instance and its force history: tutorials/01-one-instance.ipynb
      - A Monte-Carlo study to a report: tutorials/02-monte-carlo-report.ipynb
      - A reliability analysis: tutorials/03-reliability.ipynb
      - The model as a function for OpenTURNS and SALib: tutorials/04-outside-uq-tools.ipynb
  - The model: model.md
  - Model choices: model-choices.md
  - P1 and P2: p1-p2.md
  - Guides:
      - Monte-Carlo studies: guides/monte-carlo.md
      - Sensitivity analysis: guides/sensitivity.md
      - Reliability analysis: guides/reliability.md
      - Reports and figures: guides/reports.md
      - Running on a cluster: cluster.md
  - Reference:
      - Study file: reference/study-file.md
      - Run folders and output tables: reference/outputs.md
      - Python API: reference/api.md
      - Command line: reference/cli.md
  - Platforms and kernels: platforms.md
  - Validation: validation.md
  - What the tests check: tests.md
  - Performance: performance.md
  - Architecture: architecture.md
  - Taichi dependencies: taichi.md
  - Reports (generated): reports/README.md

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - mkdocs-jupyter:
      execute: true
      allow_errors: false
      include: ["tutorials/*.ipynb"]
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details

extra_css:
  - stylesheets/extra.css

# MathJax served by the site itself (docs/javascripts/mathjax/, vendored with its licence): the
# equations render offline; tests/test_site.py fails a page that loads anything from outside
extra_javascript:
  - javascripts/mathjax.js
  - javascripts/mathjax/tex-chtml-full.js
