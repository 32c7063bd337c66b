# The docs site: the pages of docs/ as chapters, and an API reference rendered from the
# docstrings by mkdocstrings. Build: pip install -e ".[docs]" && mkdocs build --strict (-> site/).
site_name: socnav
site_description: Socially compliant robot navigation among crowds - Gymnasium envs, SARL and SOCSARL-OL agents, a benchmark runner.
docs_dir: docs
# The griffe extension below is build code, not a page.
exclude_docs: |
  sphinx_roles.py
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3

# Strict builds fail on a link to a missing page or a missing heading anchor.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
      # GitHub's heading anchors, so that the pages' #links work both on GitHub and here.
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower
  - tables
  - fenced_code
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              # Many parameters are left unannotated on purpose (an env, a callable); a
              # documented parameter that is not in the signature still fails the build.
              warn_missing_types: false
              warn_unknown_params: true
            docstring_section_style: list
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Guide:
      - The env family: envs.md
      - Replay crowds (ETH/UCY): replay.md
      - Interaction scenarios: scenarios.md
      - Social-force humans: humans_social_force.md
      - Multi-robot env: multi_agent.md
      - Training with RLlib: rllib.md
      - Agents: agents.md
      - PPO baseline: ppo.md
      - The social module S: social.md
      - Benchmark runner: benchmark.md
      - Results: results.md
  - Records:
      - Training the bundled SARL: records/sarl_training.md
      - Training the observation-only SARL: records/sarl_obs.md
      - Training the social module: records/social_module.md
      - SOCSARL-OL's online loop and combination rule: records/socsarl_online.md
      - Training the PPO baseline: records/ppo_training.md
      - Training the multi-robot examples: records/multi_robot_training.md
  - Speed:
      - Speed benchmarks: speed.md
      - Env throughput: benchmarks/env_throughput.md
      - Env step against a base revision: benchmarks/step_ab.md
      - ORCA backends (pyrvo, numba): benchmarks/orca_kernel.md
      - Multi-robot env throughput: benchmarks/env_throughput_multi.md
      - SARL predict latency: benchmarks/sarl_predict.md
      - SOCSARL predict latency: benchmarks/socsarl_predict.md
      - Soak (env): benchmarks/soak.md
      - Soak (SOCSARL-OL): benchmarks/soak_socsarl.md
  - API reference:
      - Overview: api/index.md
      - Envs and registration: api/envs.md
      - Configuration: api/config.md
      - Simulator core: api/core.md
      - File writes: api/files.md
      - Observations: api/observations.md
      - Rewards: api/rewards.md
      - Humans: api/humans.md
      - Scenarios: api/scenarios.md
      - Replay crowds: api/replay.md
      - Rendering and video: api/rendering.md
      - Multi-robot env: api/multi_robot.md
      - Pretrained models: api/pretrained.md
      - SARL: api/sarl.md
      - PPO baseline: api/ppo.md
      - SOCSARL-OL: api/socsarl.md
      - Social module: api/social.md
      - Baselines and common: api/common.md
      - Benchmark: api/benchmark.md
