"""The layout of a trajectory's state (:class:`Layout`) and where a goal is read from it (:class:`Goal`).

A trajectory ``(T, D)`` is the concatenation of named *blocks* of state dimensions in a fixed
order (e.g. a robot's joints, then an object's position). Its ProMP weights are dimension-major
(docs/concepts.md#promp-basis): state dimension ``d`` owns the ``M`` weights ``d·M … d·M + M − 1``.
A :class:`Layout` holds the ordered blocks and answers, in one place, which trajectory columns and
which weight indices a block owns. A :class:`Goal` names which dims of which block, at which step
(or phase), are the goal of a task; the goal methods of :class:`~torchpromp.BayesianProMP` take one
(or a :class:`~torchpromp.Task`, whose ``goal`` it is).

Examples
--------
>>> from torchpromp.layout import Goal, Layout
>>> layout = Layout({"arm": 2, "ball": 3})
>>> layout.n_dims, layout.columns("ball").tolist(), layout.weight_index("ball", 2).tolist()
(5, [2, 3, 4], [4, 5, 6, 7, 8, 9])
>>> Goal("ball", (0, 1)).validate(layout)
Goal(block='ball', dims=(0, 1), step=-1, phase=None)
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import torch

from ._validation import as_index, check_int

__all__ = ["Goal", "Layout"]


class Layout(Mapping):
    """Ordered blocks of state dimensions, ``name -> width``: a read-only mapping.

    Parameters
    ----------
    blocks:
        A mapping ``name -> width`` (in state order), a list of ``(name, width)`` pairs, a list of
        names (one dim each: ``["x", "y"]``) or a :class:`Layout`.
    name:
        What the errors call the argument.

    Raises
    ------
    TypeError
        A string, a non-string name or an item that is neither a name nor a pair.
    ValueError
        No block, a repeated name or a width that is not an integer >= 1.
    """

    def __init__(self, blocks: Any, name: str = "blocks") -> None:
        if isinstance(blocks, Layout):
            self._blocks: dict[str, int] = dict(blocks._blocks)
            return
        if isinstance(blocks, (str, bytes)) or not isinstance(blocks, (Mapping, Sequence)):
            raise TypeError(
                f"{name} must be a mapping name -> width, a list of (name, width) pairs "
                f"or a list of names (one dim each); got {blocks!r}"
            )
        if isinstance(blocks, Mapping):
            items = list(blocks.items())
        else:
            items = []
            for item in blocks:
                if isinstance(item, str):
                    item = (item, 1)
                if not (isinstance(item, (tuple, list)) and len(item) == 2):
                    raise TypeError(
                        f"{name} items must be names or (name, width) pairs; got {item!r}"
                    )
                items.append(tuple(item))
        if not items:
            raise ValueError(f"{name} must name at least one block of state dimensions")
        names = [key for key, _ in items]
        repeated = sorted({str(n) for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(
                f"{name} has repeated names {repeated}; each block name must be unique"
            )
        out = {}
        for key, width in items:
            if not isinstance(key, str):
                raise TypeError(f"{name} must map names (str) to widths; got the key {key!r}")
            out[key] = check_int(width, f"{name}[{key!r}]", 1)
        self._blocks = out

    # ------------------------------------------------------------------ mapping
    def __getitem__(self, block: str) -> int:
        return self._blocks[block]

    def __iter__(self) -> Iterator[str]:
        return iter(self._blocks)

    def __len__(self) -> int:
        return len(self._blocks)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Layout):
            return list(self._blocks.items()) == list(other._blocks.items())
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self._blocks.items()))

    def __repr__(self) -> str:
        return f"Layout({self._blocks})"

    # ------------------------------------------------------------------ layout
    @property
    def n_dims(self) -> int:
        """State dimensions ``D`` of a trajectory (the sum of the widths)."""
        return sum(self._blocks.values())

    def check(self, block: Any, what: str = "block") -> str:
        """``block`` if it names a block, else ``ValueError`` naming ``what`` and the valid names."""
        if not isinstance(block, str) or block not in self._blocks:
            raise ValueError(
                f"{what} {block!r} does not exist; valid block names are {list(self._blocks)}"
            )
        return block

    def offset(self, block: str) -> int:
        """First state column of ``block``."""
        self.check(block)
        names = list(self._blocks)
        return sum(self._blocks[n] for n in names[: names.index(block)])

    def columns(self, block: str) -> torch.LongTensor:
        """State columns ``(width,)`` of ``block`` in a trajectory ``(T, D)``."""
        start = self.offset(block)
        return torch.arange(start, start + self._blocks[block])

    def weight_index(self, block: str, n_basis: int) -> torch.LongTensor:
        """Indices ``(width·M,)`` of ``block``'s weights in the dimension-major weight vector ``(D·M,)``,
        ``M = n_basis``: the contiguous ``offset·M … (offset + width)·M − 1``."""
        M = check_int(n_basis, "n_basis", 1)
        start = self.offset(block)
        return torch.arange(start * M, (start + self._blocks[block]) * M)


def _steps(step: Any) -> int | tuple[int, ...]:
    """``step`` (an integer or a non-empty sequence of them) normalised; booleans and floats are errors."""
    if isinstance(step, torch.Tensor) and step.dim() == 0 and not step.is_floating_point():
        step = step.item()
    if isinstance(step, numbers.Integral) and not isinstance(step, bool):
        return int(step)
    if isinstance(step, (str, bytes)) or not isinstance(step, (Sequence, torch.Tensor)):
        raise TypeError(
            f"Goal.step must be an integer step index or a sequence of them; got {step!r}"
        )
    out = [s.item() if isinstance(s, torch.Tensor) and s.dim() == 0 else s for s in step]
    if not out:
        raise ValueError("Goal.step must name at least one step; got an empty sequence")
    if any(isinstance(s, bool) or not isinstance(s, numbers.Integral) for s in out):
        raise TypeError(
            f"Goal.step must be an integer step index or a sequence of them; got {step!r}"
        )
    return tuple(int(s) for s in out)


@dataclasses.dataclass(frozen=True)
class Goal:
    """Where a goal is read: ``dims`` of ``block`` at ``step`` (or at ``phase``).

    Parameters
    ----------
    block:
        Name of the block the goal is read from.
    dims:
        Block-relative dims (an integer or a sequence; negative counts from the block's end once
        validated against a :class:`Layout`); ``q = len(dims)``.
    step:
        Step index of the trajectory (``-1``: the last) or a sequence of them: the goal holds the
        ``dims`` at each, step-major. Ignored where ``phase`` is given.
    phase:
        A phase in ``[0, 1]`` (or a sequence of them) in place of ``step``.

    Raises
    ------
    TypeError, ValueError
        A block that is not a string, dims or steps that are not integers, a phase outside
        ``[0, 1]``.
    """

    block: str
    dims: tuple[int, ...]
    step: int | tuple[int, ...] = -1
    phase: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        if not isinstance(self.block, str):
            raise TypeError(f"Goal.block must be a block name (str); got {self.block!r}")
        dims = (self.dims,) if isinstance(self.dims, numbers.Integral) else self.dims
        if isinstance(dims, torch.Tensor):
            dims = dims.tolist()
        if isinstance(dims, Sequence) and not isinstance(dims, (str, bytes)) and not dims:
            raise ValueError("Goal.dims must name at least one dim; got an empty sequence")
        if (
            isinstance(dims, (str, bytes))
            or not isinstance(dims, Sequence)
            or any(isinstance(d, bool) or not isinstance(d, numbers.Integral) for d in dims)
        ):
            raise TypeError(
                f"Goal.dims must be an integer or a non-empty sequence of integers; "
                f"got {self.dims!r}"
            )
        put(self, "dims", tuple(int(d) for d in dims))
        put(self, "step", _steps(self.step))
        if self.phase is not None:
            phases = (self.phase,) if isinstance(self.phase, numbers.Real) else tuple(self.phase)
            if not phases or any(
                isinstance(p, bool)
                or not isinstance(p, numbers.Real)
                or not (math.isfinite(p) and 0.0 <= p <= 1.0)
                for p in phases
            ):
                raise ValueError(
                    f"Goal.phase must be a number in [0, 1] or a sequence of them; "
                    f"got {self.phase!r}"
                )
            put(
                self,
                "phase",
                float(phases[0])
                if isinstance(self.phase, numbers.Real)
                else tuple(float(p) for p in phases),
            )

    @classmethod
    def of(cls, goal: Any) -> Goal:
        """``goal`` as a :class:`Goal`: a Goal itself, or a ``(block, dims)`` pair (at the last step)."""
        if isinstance(goal, Goal):
            return goal
        if isinstance(goal, (tuple, list)) and len(goal) == 2:
            return cls(goal[0], goal[1])
        raise TypeError(
            f"a goal must be a torchpromp.Goal or a (block, dims) pair, e.g. "
            f"('object', (0, 1)); got {goal!r}"
        )

    def validate(self, layout: Layout, name: str = "goal") -> Goal:
        """This goal with its dims checked against ``layout`` (negative dims resolved), or ``ValueError``."""
        layout.check(self.block, f"{name} block")
        width = layout[self.block]
        try:
            index = as_index(
                list(self.dims), width, f"{name} dims of block {self.block!r} (width {width})"
            )
        except TypeError as exc:
            raise ValueError(str(exc)) from exc
        return dataclasses.replace(self, dims=tuple(index.tolist()))

    @property
    def size(self) -> int:
        """Number of goal values: ``len(dims)`` times the number of steps (or phases)."""
        where = self.step if self.phase is None else self.phase
        return len(self.dims) * (len(where) if isinstance(where, tuple) else 1)

    def steps(self) -> list[int]:
        """The steps as a list (``ValueError`` for a goal given by phase)."""
        if self.phase is not None:
            raise ValueError(f"this goal is given by phase ({self.phase}), not by step")
        return list(self.step) if isinstance(self.step, tuple) else [self.step]

    def phases(self) -> list[float] | None:
        """The phases as a list, or None for a goal given by step."""
        if self.phase is None:
            return None
        return list(self.phase) if isinstance(self.phase, tuple) else [self.phase]
