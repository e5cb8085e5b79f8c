site_name: torchpromp
site_description: Bayesian probabilistic movement primitives with active learning, in PyTorch
repo_name: torchpromp
theme:
  name: material
  font: false  # system fonts: no request to a font service (the docs work offline)
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - tables
  - toc:
      permalink: true
hooks:
  - docs/_hooks/mathjax.py  # MathJax is served from the site: equations render offline
extra_javascript:
  - javascripts/mathjax-config.js
  - javascripts/mathjax/tex-svg-full.js
exclude_docs: |
  _griffe/
  _hooks/
  _tools/
plugins:
  - search
  - mkdocs-jupyter:
      execute: false          # outputs are stored in examples/*.ipynb (README there: regenerate)
      include_source: true
      include_requirejs: false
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
      - Bring your own data: your_data.md
      - Simulator: simulator.md
      - Second task (xArm reach): second_task.md
      - Running the experiments: experiments.md
      - Design choices: design_choices.md
      - Reproduction report: reproduction.md
      - Reproduction tables: figures/full/tables.md
  - Notebooks:
      - ProMP basics: notebooks/01_promp_basics.ipynb
      - Epistemic vs aleatoric: notebooks/02_epistemic_vs_aleatoric.ipynb
      - Active imitation on the Panda: notebooks/03_active_imitation_panda.ipynb
      - Gradient vs TPE: notebooks/04_gradient_vs_tpe.ipynb
      - Your own task: notebooks/05_your_own_task.ipynb
      - Your own demonstrations: notebooks/06_your_own_demonstrations.ipynb
      - Real recorded demonstrations: notebooks/07_real_demonstrations.ipynb
  - API reference:
      - Basis: api/basis.md
      - Distributions: api/distributions.md
      - Entropy: api/entropy.md
      - Bayesian GMM: api/bgmm.md
      - Bayesian ProMP: api/promp.md
      - Trajectories and via points: api/trajectory.md
      - Demonstration files: api/demos.md
      - Bundled data sets: api/datasets.md
      - Teaching sessions: api/teach.md
      - Layout and goal: api/layout.md
      - Task: api/task.md
      - Joint limits: api/limits.md
      - Optimisers: api/optim.md
      - Active learning: api/active.md
      - Simulator: api/sim.md
      - Experiments: api/experiments.md
      - Command line: api/cli.md
