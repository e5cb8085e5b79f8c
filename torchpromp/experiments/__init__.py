"""Reproduction of the paper's experiments (Section V, docs/experiments.md): one runner per figure.

Example
-------
>>> from torchpromp.experiments import reproduce                   # doctest: +SKIP
>>> reproduce("fig4", out="results", quick=True, jobs=2)           # results/fig4.{csv,json,png}
"""

from .figures import LABELS, reproduce, summarise
from .runner import BACKENDS, ExperimentInterrupted, Job, RepetitionError, run_tasks, write_json
from .settings import FIGURE_NAMES, OPTIMIZERS, Settings, settings_for

__all__ = ["LABELS", "reproduce", "summarise", "BACKENDS", "ExperimentInterrupted", "Job", "RepetitionError",
           "run_tasks", "write_json", "FIGURE_NAMES", "OPTIMIZERS", "Settings", "settings_for"]


def __getattr__(name: str):
    if name == "Task":
        from . import runner

        return runner.__getattr__("Task")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
