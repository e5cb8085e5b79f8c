"""Import an object named ``"module:attribute"``, finding the module in given folders first.

Used by ``torchpromp run --task module:function`` (the working directory, as ``python -m`` puts
it on ``sys.path``) and by ``teach``'s ``executor`` (the session folder, then the working
directory).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def split_spec(spec: Any, name: str) -> tuple[str, str]:
    """``"module:attribute"`` -> ``(module, attribute)``; a ``ValueError`` naming ``name`` otherwise."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ValueError(
            f"{name} must be 'module:function' (e.g. 'my_robot:execute'); got {spec!r}"
        )
    module, attribute = spec.split(":")
    return module, attribute


def import_object(spec: str, name: str, folders: Sequence[str | Path] = ()) -> Any:
    """The attribute named by ``spec = "module:attribute"``.

    Parameters
    ----------
    spec:
        ``"module:attribute"``, the module a dotted import name.
    name:
        What ``spec`` is, for error messages (e.g. ``"executor"``).
    folders:
        Folders searched for the module before the rest of ``sys.path``: each is put at the front
        of ``sys.path`` (as ``python -m`` does with the working directory) and stays there, so the
        module's own later imports of its neighbours work too.

    Raises
    ------
    ValueError
        If ``spec`` is not ``"module:attribute"``, the module is not found (naming where it was
        looked for), or it has no such attribute. An import error raised *inside* the module
        propagates unchanged.
    """
    module_name, attribute = split_spec(spec, name)
    for folder in reversed([str(Path(f).resolve()) for f in folders]):
        if folder not in sys.path:
            sys.path.insert(0, folder)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module_name.startswith(exc.name):
            raise  # the module exists but imports something missing: the user's error, shown as is
        where = ", ".join(str(Path(f).resolve()) for f in folders)
        raise ValueError(
            f"{name} {spec!r}: no module {module_name!r} "
            f"({'in ' + where + ' or ' if where else ''}on sys.path)"
        ) from exc
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ValueError(
            f"{name} {spec!r}: module {module_name!r} ({getattr(module, '__file__', '?')}) "
            f"has no attribute {attribute!r}"
        ) from None
