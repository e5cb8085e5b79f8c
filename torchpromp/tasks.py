"""The tasks ``torchpromp run --task`` knows: registered entry points, or any ``module:function``.

A task factory is a function that returns a :class:`~torchpromp.Task`. ``torchpromp run --task``
accepts

- a **registered name**: installed packages register factories under the entry-point group
  :data:`ENTRY_POINT_GROUP` (``torchpromp.tasks``), as torchpromp registers its own built-in tasks
  (``panda-throw``, ``xarm-reach``) in its ``pyproject.toml``::

      [project.entry-points."torchpromp.tasks"]
      my-task = "my_package.tasks:make_task"

- or ``"module:function"`` of any importable factory; the working directory is importable, as
  with ``python -m`` (``torchpromp run --task my_file:make_task`` finds ``./my_file.py``).

Examples
--------
>>> from torchpromp.tasks import registered_tasks
>>> sorted(registered_tasks())                                  # doctest: +SKIP
['panda-throw', 'xarm-reach']
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from ._imports import import_object

__all__ = ["ENTRY_POINT_GROUP", "make_task", "registered_tasks", "run_name", "task_factory"]

ENTRY_POINT_GROUP = "torchpromp.tasks"
"""Entry-point group under which packages register task factories (name -> ``module:function``)."""


def _entry_points() -> dict[str, Any]:
    found: dict[str, Any] = {}
    for point in entry_points(group=ENTRY_POINT_GROUP):
        if found.setdefault(point.name, point).value != point.value:
            raise ValueError(
                f"task {point.name!r} is registered twice under {ENTRY_POINT_GROUP!r}: "
                f"{found[point.name].value!r} and {point.value!r}; uninstall one"
            )
    return dict(sorted(found.items()))


def registered_tasks() -> dict[str, str]:
    """Registered task name -> ``"module:function"`` of its factory, sorted by name.

    Read from the installed distributions' entry points of :data:`ENTRY_POINT_GROUP`; a name that
    two distributions register with different factories raises ``ValueError`` naming both.
    """
    return {name: point.value for name, point in _entry_points().items()}


def task_factory(task: str) -> Callable[..., Any]:
    """The factory of ``task``: a registered name, or ``"module:function"`` (the working
    directory searched first).

    Raises ``ValueError`` for an unknown name (listing the registered ones), a module that is not
    found or a missing function, ``TypeError`` if the object is not callable.
    """
    if not isinstance(task, str):
        raise TypeError(
            f"task must be a registered task name or 'module:function'; got {type(task).__name__}"
        )
    registered = _entry_points()
    if task in registered:
        factory = registered[task].load()
    elif ":" in task:
        factory = import_object(task, "task", folders=[Path.cwd()])
    else:
        names = ", ".join(registered) or "none installed"
        raise ValueError(
            f"task must be a registered task ({names}) or 'module:function' of a "
            f"function that returns a Task; got {task!r}"
        )
    if not callable(factory):
        raise TypeError(
            f"task {task!r} must name a function that returns a Task; got a "
            f"{type(factory).__name__}"
        )
    return factory


def make_task(task: str, **options: Any) -> Any:
    """The :class:`~torchpromp.Task` of ``task`` (see :func:`task_factory`), built with ``options``.

    Raises ``TypeError`` if the factory returns anything but a ``Task``.
    """
    from .task import Task  # torch: not needed to list or resolve the tasks (``--help``)

    built = task_factory(task)(**options)
    if not isinstance(built, Task):
        raise TypeError(
            f"task {task!r} must return a torchpromp.Task; its factory returned a "
            f"{type(built).__name__}"
        )
    return built


def run_name(task: str) -> str:
    """The name of ``task``'s output files: the registered name, or ``module.function``."""
    return task.replace(":", ".")
