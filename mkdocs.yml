# The documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (live) or
# `mkdocs build --strict` (into site/; what CI and tests/test_docs.py run).
site_name: teleop_gym
site_description: Delayed bilateral teleoperation as a Gymnasium environment, and a benchmark suite around it
docs_dir: docs
site_dir: site
# pages as page.html, so the site also reads from the file system and raw HTML (<video>) paths
# are relative to the site root
use_directory_urls: false
strict: true

theme:
  name: material
  font: false  # no Google Fonts: the site makes no request outside itself
  features:
    - navigation.top
    - content.code.copy

# the figures, clips and reports of benchmarks/results/ and baselines/results/, served at their
# repository paths; the Sphinx roles of the docstrings as plain code
hooks:
  - docs/hooks.py

exclude_docs: |
  /hooks.py
  __pycache__/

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
  - pymdownx.superfences
  - pymdownx.snippets:
      # `--8<-- "README.md:commands"`: README sections shown on the site, one source
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null  # the docstrings are Markdown with Sphinx roles
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            members_order: source
            filters: ["!^_"]
            heading_level: 1  # the module is the API page's title
            separate_signature: true
            show_signature_annotations: true

nav:
  - Home: index.md
  - The environment: environment.md
  - The channel on any environment: wrappers.md
  - "Master and slave as two agents": multiagent.md
  - Thousands of envs at once: engine.md
  - Controllers: controllers.md
  - See it and drive it: see-and-drive.md
  - A device at the master: device.md
  - Stability certificates: stability.md
  - Results:
      - Benchmark: benchmark.md
      - "The grid: outcomes, boundaries, certificates": grid.md
      - "A third engine: MuJoCo": mujoco.md
      - Robustness: robustness.md
      - Speed: speed.md
  - Learned policies:
      - The studies: learned.md
      - Training and evaluation: baselines.md
  - More than one machine: cluster.md
  - Design: design.md
  - Result files:
      - Files and units: benchmarks/results/README.md
      - Summary: benchmarks/results/summary.md
      - Claims: benchmarks/results/claims.md
      - Statistical rows: benchmarks/results/stats.md
      - Cross-backend: benchmarks/results/cross_backend.md
      - Mbar, Bbar scaling: benchmarks/results/scaling.md
      - Grid leaderboard: benchmarks/results/grid.md
      - Robustness report: benchmarks/results/robustness.md
      - Learned policies' studies: baselines/results/study.md
      - Learned residuals on the grid: baselines/results/grid_learned.md
      - Older learned models: baselines/results/learned.md
      - Behaviour cloning: baselines/results/offline.md
  - API reference:
      - teleop_gym.env: api/env.md
      - teleop_gym.config: api/config.md
      - teleop_gym.channel: api/channel.md
      - teleop_gym.control: api/control.md
      - teleop_gym.vector: api/vector.md
      - teleop_gym.sb3: api/sb3.md
      - teleop_gym.batch: api/batch.md
      - teleop_gym.metrics: api/metrics.md
      - teleop_gym.stability: api/stability.md
      - teleop_gym.scenarios: api/scenarios.md
      - teleop_gym.operator: api/operator.md
      - teleop_gym.tasks: api/tasks.md
      - teleop_gym.runner: api/runner.md
      - teleop_gym.faults: api/faults.md
      - teleop_gym.device: api/device.md
      - teleop_gym.multiagent: api/multiagent.md
      - teleop_gym.wrappers: api/wrappers.md
