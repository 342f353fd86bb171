# The documentation site: `mkdocs build` (into site/, ignored by git) or `mkdocs serve`.
# Needs the `docs` extra (pip install -e '.[docs]'); tests/test_docs.py builds it with --strict.
site_name: consensus_env
site_description: Networked pymunk arms under an observer-based adaptive task-space consensus controller, with operator RL environments
docs_dir: docs
strict: true
# `consensus-env networks` caches its runs beside its figures (docs/img/cells, ignored by git)
exclude_docs: |
  img/cells/

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow

nav:
  - Overview: index.md
  - Environments: environments.md
  - Reproducing Sec. V: reproduce.md
  - The manipulability benchmark: benchmark.md
  - Trained operators: training.md
  - Human operator models: humans.md
  - Failures: failures.md
  - Networks: networks.md
  - Tug of war: tug_of_war.md
  - "Sluggishness: Remark 5's teleoperator": sluggishness.md
  - A cooperative team: team.md
  - Choosing a plant: plants.md
  - Playing, recording, replaying: play.md
  - Speed: speed.md
  - Guarantees: guarantees.md
  - Extending: extending.md
  - API reference: api.md

# Broken links and anchors are warnings, so the strict build fails on them.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            # No docstring parser: the docstrings are prose (Markdown with ``code``), and the few
            # numpy-style "Parameters" sections are followed by free paragraphs that the numpy
            # parser reads as further parameters (garbling them, with a warning each). Unparsed,
            # every docstring is shown as written and the strict build stays meaningful.
            docstring_style: null
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            show_source: false
            show_submodules: false
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
