# The manual as a site: `make docs` builds it into site/ (git-ignored), `make test` builds it with --strict
# (tests/test_docs_site.py). Everything it needs is in the dev extra; nothing is fetched at build time
# (no social cards, no privacy plugin downloads, no inventories), and the search index is built in. The one
# thing a reader's browser fetches when online: Mermaid, which the theme loads to draw docs/dataflow.md's graph
# (offline that page shows the graph's source).
site_name: manami
site_description: Social robots that learn what a person enjoys without boring them (FRAC-Q-learning)
docs_dir: docs
site_dir: site
# the manual's own folder holds a script that writes its experiment pages; it is no page
exclude_docs: |
  experiments/make_docs.py
  __pycache__/
theme:
  name: material
  # the system's fonts: Google Fonts would be fetched by every reader's browser
  font: false
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
  palette:
    primary: deep orange
nav:
  - Home: index.md
  - Quick start: getting-started.md
  - Using manami:
      - The learner: learner.md
      - The robot on the bus: robot.md
      - A fleet: fleet.md
      - Meet manami in your browser: browser.md
      - Experiments: experiments.md
  - Running studies safely:
      - Participants' data: participants-data.md
      - Encryption at rest: encryption.md
      - Security: security.md
      - Safety and hostile input: safety.md
      - Reliability: reliability.md
      - Deployment: deployment.md
  - Inside manami:
      - Design: design.md
      - The dataflow: dataflow.md
      - Adding an algorithm: adding-an-algorithm.md
      - Adding a back-end: adding-a-backend.md
      - Development: development.md
  - API reference:
      - Overview: api/index.md
      - protocol.messages: api/messages.md
      - protocol.keys: api/keys.md
      - protocol.services: api/services.md
      - protocol.codec: api/codec.md
      - protocol.bus: api/bus.md
      - protocol.catalogue: api/catalogue.md
      - protocol.sensors: api/sensors.md
      - protocol.schemas: api/schemas.md
      - protocol.tls: api/tls.md
      - protocol.errors: api/errors.md
      - protocol.steplog: api/steplog.md
      - protocol.choreography: api/choreography.md
# --strict turns each of these into an error: a page outside the nav, a link to a missing page or anchor
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences:
      custom_fences:
        # docs/dataflow.md's graph (manami dataflow)
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: false
            members_order: source
            # a message's fields are its API even where they carry no docstring of their own
            show_if_no_docstring: true
            docstring_style: sphinx
