site_name: torchpromp
site_description: Bayesian probabilistic movement primitives with active learning, in PyTorch
repo_name: torchpromp
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - tables
  - toc:
      permalink: true
extra_javascript:
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
exclude_docs: |
  _griffe/
  _tools/
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            extensions:
              - docs/_griffe/numpydoc_fixes.py:NumpydocFixes
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - Concepts: concepts.md
  - User guide:
      - Active learning: active_learning.md
      - Bring your own task: your_own_task.md
      - Simulator: simulator.md
      - Running the experiments: experiments.md
      - Design choices: design_choices.md
      - Reproduction report: reproduction.md
  - API reference:
      - Basis: api/basis.md
      - Distributions: api/distributions.md
      - Entropy: api/entropy.md
      - Bayesian GMM: api/bgmm.md
      - Bayesian ProMP: api/promp.md
      - Task: api/task.md
      - Optimisers: api/optim.md
      - Active learning: api/active.md
      - Simulator: api/sim.md
      - Experiments: api/experiments.md
      - Command line: api/cli.md
