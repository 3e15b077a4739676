site_name: snakectl
site_description: Gaits, planner and onboard controller of a 12-joint snake robot
docs_dir: docs
site_dir: site
# Built with `make docs` (mkdocs build --strict): any warning — a broken link, a missing
# page or anchor, a docstring griffe cannot read — fails the build.

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_submodules: true
            show_source: false
            members_order: source
            show_root_heading: false
            heading_level: 2
            show_if_no_docstring: false
            filters: ["!^_"]

nav:
  - Home: index.md
  - Design: design.md
  - Guides:
      - Gaits: gaits.md
      - CAN servo bus: can.md
      - Zenoh bus and log: bus.md
      - Planner: planner.md
      - Daemon and deployment: daemon.md
      - Fleet: fleet.md
      - Scenarios: scenarios.md
  - Results:
      - Validation: validation.md
      - Dynamics: dynamics.md
      - Performance: performance.md
      - Pose estimation: estimation.md
      - Turning gaits compared: turning.md
  - API:
      - gaits: api/gaits.md
      - planner: api/planner.md
      - drivers: api/drivers.md
      - sim: api/sim.md
      - firmware_host: api/firmware_host.md
      - snakectl: api/snakectl.md
  - Changelog: changelog.md
