"""Where the active layer gets its layout: a :class:`~torchpromp.Task`, or the older arguments."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

from ..task import default_task
from ..task import Task, box_from_pairs

__all__ = ["LayoutMixin", "resolve_task", "warn_goal_space"]


def warn_goal_space(caller: str, stacklevel: int = 4) -> None:
    warnings.warn(
        f"{caller}: the goal_space ((lo, hi), ...) form is deprecated and will be removed in the "
        "next release; pass task=torchpromp.Task(..., goal_bounds=(2, q) box) instead",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def resolve_task(
    task: Any,
    model: Any = None,
    *,
    goal_space: Any = None,
    goal_time: int | None = None,
    caller: str = "active",
) -> Task:
    """The task to use: ``task`` itself, or the model's default layout with the older arguments applied.

    ``task`` may be a :class:`Task`, None (:func:`torchpromp.task.default_task` of ``model``) or,
    from a positional call of the older signatures, a ``((lo, hi), ...)`` goal space.
    ``goal_space`` (deprecated, with a ``DeprecationWarning``) and ``goal_time`` override the box and
    the goal step of the default layout.
    """
    if task is not None and not isinstance(task, Task):
        if goal_space is not None:
            raise TypeError(f"{caller}: got a goal space twice (positionally and as goal_space=)")
        goal_space, task = task, None
    if isinstance(task, Task):
        if goal_space is not None:
            raise ValueError(
                f"{caller}: give task or goal_space, not both (the task has its goal_bounds)"
            )
        if goal_time is not None and goal_time != task.goal_time:
            return task.replace(goal=dataclasses.replace(task.goal, step=goal_time))
        return task
    base = default_task(model)
    changes: dict = {}
    if goal_space is not None:
        warn_goal_space(caller)
        changes["goal_bounds"] = box_from_pairs(goal_space)
    if goal_time is not None:
        changes["goal"] = dataclasses.replace(base.goal, step=goal_time)
    return base.replace(**changes) if changes else base


class LayoutMixin:
    """For classes built before the model is known: the given task, or the model's default layout.

    ``_init_layout(task, goal_space, caller)`` validates (and warns about) the older ``goal_space``
    once; ``_task_for(model)`` is then the task to use with ``model``.
    """

    task: Task | None = None
    _legacy_bounds = None

    def _init_layout(self, task: Any, goal_space: Any, caller: str) -> None:
        if task is not None and not isinstance(task, Task):
            raise TypeError(
                f"{caller}: task must be a torchpromp.Task or None; got {type(task).__name__}"
            )
        if task is not None and goal_space is not None:
            raise ValueError(
                f"{caller}: give task or goal_space, not both (the task has its goal_bounds)"
            )
        self.task = task
        if goal_space is not None:
            warn_goal_space(caller, stacklevel=5)
            self._legacy_bounds = box_from_pairs(goal_space)

    def _task_for(self, model: Any) -> Task:
        if self.task is not None:
            return self.task
        base = default_task(model)
        return (
            base if self._legacy_bounds is None else base.replace(goal_bounds=self._legacy_bounds)
        )
