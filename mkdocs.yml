# the documentation, built with Zensical (which reads this file): `zensical serve` to read it,
# `zensical build --strict` (CI) to check every page, link and anchor; the CLI reference in
# docs/reference/cli.md is written by `python scripts/cli_reference.py` (CI checks it is current)
site_name: formation-cosim
site_description: Co-simulation of attack detection and mitigation in mobile robot formations
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options: {show_source: false, show_root_heading: true, members_order: source, docstring_style: sphinx,
                    show_signature_annotations: true, separate_signature: true}
validation:
  links: {absolute_links: warn, unrecognized_links: warn, anchors: warn}
nav:
  - Home: index.md
  - Tutorial:
      - The first run: tutorial/first-run.md
      - From Python (a notebook): tutorial/python.md
      - The FMUs in another tool: tutorial/another-tool.md
      - Components over Zenoh and CAN: tutorial/remote.md
      - A campaign: tutorial/campaign.md
  - How-to guides:
      - Real drives: how-to/real-drives.md
      - Watch a run in Foxglove (MCAP): how-to/foxglove.md
      - A campaign on a cluster: how-to/cluster.md
      - Secure the links (TLS): how-to/secure-links.md
      - Any FMUs, any SSP: how-to/any-fmu.md
      - Real SocketCAN in a VM: how-to/vcan.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - Scenario files: reference/scenario-files.md
      - Campaign files: reference/campaign-files.md
      - Outputs: reference/outputs.md
      - The FMUs: reference/fmus.md
      - Tests: reference/tests.md
      - Benchmarks: reference/benchmarks.md
  - Explanation:
      - The thesis, as read here: explanation/thesis-readings.md
      - Co-simulation semantics: explanation/semantics.md
      - The FMI boundary: explanation/fmi-boundary.md
      - How the detectors are scored: explanation/detectors.md
      - Architecture: explanation/architecture.md
