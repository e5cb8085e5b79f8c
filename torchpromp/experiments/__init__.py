"""Reproduction of the paper's experiments (Section V, docs/experiments.md): one runner per figure.

Examples
--------
>>> from torchpromp.experiments import reproduce, settings_for
>>> settings_for("fig4", quick=True).strategies                   # what Fig 4 compares
('il_active', 'il_random', 'il_min_likelihood')
>>> reproduce("fig4", out="results", quick=True, jobs=2)  # doctest: +SKIP
"""

from .figures import LABELS, reproduce, summarise
from .runner import BACKENDS, ExperimentInterrupted, Job, RepetitionError, run_tasks, write_json
from .settings import FIGURE_NAMES, OPTIMIZERS, Settings, settings_for

__all__ = [
    "LABELS",
    "reproduce",
    "summarise",
    "BACKENDS",
    "ExperimentInterrupted",
    "Job",
    "RepetitionError",
    "run_tasks",
    "write_json",
    "FIGURE_NAMES",
    "OPTIMIZERS",
    "Settings",
    "settings_for",
]
