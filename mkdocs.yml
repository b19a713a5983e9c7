site_name: ej-gym
site_description: >-
  Provably correct motion control of elastic-joint robot arms: exact feedback linearization,
  certificates of whole sets of initial states, a Gymnasium environment and coverage synthesis.
docs_dir: docs
exclude_docs: |
  _ext/
site_dir: site
# adds docs/scenarios.md (the scenario format) to the nav when the file exists
hooks:
  - docs/_ext/hooks.py
strict: true

theme:
  name: material
  # no web fonts and no external assets: the site builds and reads offline
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_section_style: list
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
            merge_init_into_class: true
            separate_signature: false
            show_signature_annotations: false
            # the docstrings use ``literal`` (reST style) and `Google` sections: warn on nothing
            # a reader would not see
            docstring_options:
              ignore_init_summary: true
              warn_unknown_params: false
              warn_missing_types: false

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The command line: cli.md
  - The environment: environment.md
  - Certificates and coverage: certificates.md
  - Theory: theory.md
  - Architecture: architecture.md
  - Synthesis:
      - synthesis/README.md
      - Reusing paths: synthesis/reuse-paths.md
  - Comparing demonstrators: comparison/README.md
  - Agents: agents.md
  - Teaching by hand: teach.md
  - Examples: examples.md
  - API reference:
      - Overview: api/index.md
      - ej_gym: api/ej_gym.md
      - ej_gym.certificates.rollout: api/certify.md
      - ej_gym.certificates.box: api/box_certificate.md
      - ej_gym.coverage: api/coverage.md
      - ej_gym.coverage.boxes: api/box_coverage.md
      - ej_gym.coverage.proposals: api/coverage_strategies.md
      - ej_gym.synthesis: api/synthesis.md
      - ej_gym.synthesis.refine: api/refine.md
      - ej_gym.demonstrators.registry: api/demonstrators.md
      - ej_gym.certificates.controller: api/controller.md
      - ej_gym.certificates.checker: api/checker.md
      - ej_gym.certificates.enclosure: api/enclosure.md
      - ej_gym.task.scenario: api/scenario.md
      - ej_gym.task.arrays: api/task.md
      - ej_gym.model.linear: api/linear.md
      - ej_gym.model.dynamics: api/dynamics.md
      - ej_gym.model.simulate: api/simulate.md
      - ej_gym.model.steering: api/steering.md
      - ej_gym.envs: api/envs.md
      - ej_gym.wrappers: api/wrappers.md
      - planners: api/planners.md

validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
