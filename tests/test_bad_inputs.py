"""Table of bad inputs across the public API and the CLI.

Every row gives a call with one bad input, the exception type it must raise and a regular
expression the message must match — the argument's name (and, where it matters, what is valid).
CLI rows run the Typer app in-process (``CliRunner``) and require exit code 2 and a single line
of output, never a traceback.
"""

from __future__ import annotations

import re
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import torchpromp as tp
from torchpromp import active, entropy, optim
from torchpromp import experiments as ex
from torchpromp.cli import app

DATA = Path(__file__).resolve().parent / "data"
F64 = torch.float64


# ------------------------------------------------------------------------------ shared objects
@lru_cache(maxsize=None)
def basis() -> tp.RBFBasis:
    return tp.RBFBasis(5, 50)


@lru_cache(maxsize=None)
def demos() -> torch.Tensor:
    t = torch.linspace(0, 1, 50, dtype=F64)
    return torch.stack(
        [torch.stack([a * t, t**2 + 0.1 * a, a * t + 1], -1) for a in (0.5, 1.0, 1.5, 2.0, 2.5)]
    )


@lru_cache(maxsize=None)
def model() -> tp.BayesianProMP:
    return tp.BayesianProMP(basis(), blocks={"robot": 1, "object": 2}).fit(demos())


@lru_cache(maxsize=None)
def student() -> tp.MultivariateStudentT:
    return tp.MultivariateStudentT(
        torch.tensor(5.0, dtype=F64), torch.zeros(3, dtype=F64), torch.eye(3, dtype=F64)
    )


@lru_cache(maxsize=None)
def mixture() -> tp.StudentTMixture:
    return tp.StudentTMixture(
        torch.tensor([0.4, 0.6], dtype=F64),
        torch.tensor([5.0, 7.0], dtype=F64),
        torch.zeros(2, 3, dtype=F64),
        torch.eye(3, dtype=F64).expand(2, 3, 3),
    )


@lru_cache(maxsize=None)
def gmm() -> tp.GaussianMixture:
    return tp.GaussianMixture(
        torch.tensor([0.5, 0.5], dtype=F64),
        torch.zeros(2, 3, dtype=F64),
        torch.eye(3, dtype=F64).expand(2, 3, 3),
    )


@lru_cache(maxsize=None)
def small_db():
    return _sim().load_database("small")


def _sphere(x):
    return -(x**2).sum(-1)


BOX = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=F64)
GOAL = torch.tensor([[1.2, 1.0]], dtype=F64)
#: The task of model(): its blocks, the object's final (x, y) as the goal.
TASK = tp.Task(
    blocks={"robot": 1, "object": 2},
    robot="robot",
    goal=("object", (0, 1)),
    goal_bounds=[[0.0, 0.0], [2.0, 2.0]],
    n_steps=50,
)

ROWS: list[tuple[str, object, type, str]] = []


def row(name: str, call, exc: type, pattern: str) -> None:
    ROWS.append((name, call, exc, pattern))


# issue 28: teach, demos, via points, tasks ------------------------------------------------------
_TEACH_TASK = """
duration = 2.0
n_steps = 20
robot = "arm"
[blocks]
arm = 2
cup = 2
[goal]
block = "cup"
dims = [0, 1]
low = [0.0, 0.0]
high = [1.0, 1.0]
"""


def _teach(old: str = "", new: str = "", csv: dict | None = None, **kwargs):
    """One ``teach --once`` step in a fresh session folder whose task file has ``old`` -> ``new``."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="teach_") as tmp:
        folder = Path(tmp)
        (folder / "task.toml").write_text(_TEACH_TASK.replace(old, new) if old else _TEACH_TASK)
        for name, text in (csv or {}).items():
            (folder / name).write_text(text)
        return tp.teach.teach_step(folder, once=True, echo=lambda s: None, **kwargs)


_GOOD_CSV = "time,arm.0,arm.1,cup.0,cup.1\n0,0,0,0,0\n1,1,1,1,1\n"
for old, new, p in (
    ("n_steps = 20", "n_steps = 1", "'n_steps' must be an integer >= 2; got 1"),
    ("n_steps = 20", "n_steps = 2.5", "'n_steps' must be an integer >= 2; got 2.5"),
    ("n_steps = 20", 'n_steps = 20\nseed = "x"', "'seed' must be an integer >= 0; got 'x'"),
    ("n_steps = 20", "n_steps = 20\nseed = -1", "'seed' must be an integer >= 0; got -1"),
    ("high = [1.0, 1.0]", "high = [1, 1, 1]", r"'goal.high' must be a list of 2 numbers"),
    ("duration = 2.0", 'duration = "2s"', r"'duration' must be a number of seconds > 0"),
    (
        "high = [1.0, 1.0]",
        'high = [1.0, 1.0]\n[limits]\npolicy = "squash"',
        "'limits.policy' must be one of",
    ),
):
    row(
        f"teach task.toml {new!r}",
        lambda old=old, new=new: _teach(old, new),
        ValueError,
        "task.toml: " + p,
    )
row(
    "teach: a bad CSV sorting first",
    lambda: _teach(csv={"a_bad.csv": "time,x.0\n0,1\n1,2\n", "b_good.csv": _GOOD_CSV}),
    ValueError,
    r"a_bad.csv, line 1: columns \['x.0'\]",
)
row(
    "teach: a missing session folder",
    lambda: tp.teach.load_teaching_task("/does_not_exist/session"),
    ValueError,
    "/does_not_exist/session does not exist",
)
row(
    "teach(execute=True, once=True)",
    lambda: _teach(execute=True),
    ValueError,
    "execute.*cannot be combined",
)
for times, p in (
    ([0.0, 1.0, 0.5], r"times\[1\] must be strictly increasing"),
    ([0.0, 1.0, 1.0], r"times\[1\] must be strictly increasing"),
    ([0.0, float("nan"), 2.0], r"times\[1\] holds nan"),
):
    row(
        f"Demonstrations(times[1]={times})",
        lambda t=times: tp.demos.Demonstrations(
            [np.zeros((3, 1))] * 2, [np.arange(3.0), np.array(t)], ["a.0"]
        ),
        ValueError,
        p,
    )
for v in (float("nan"), float("inf")):
    row(
        f"Demonstrations(trajectories[1] holds {v})",
        lambda v=v: tp.demos.Demonstrations(
            [np.zeros((2, 1)), np.array([[0.0], [v]])], None, ["a.0"]
        ),
        ValueError,
        r"trajectories\[1\] holds .* at sample 1, column 'a.0'",
    )
for v, e in ((1.5, ValueError), ("3", TypeError), (True, TypeError)):
    row(
        f"ViaPoint(step={v!r})",
        lambda v=v: tp.ViaPoint("object", [0.5, 0.5], step=v),
        e,
        "ViaPoint.step",
    )
row(
    "ViaPoint(phase='0.5')",
    lambda: tp.ViaPoint("object", [0.5, 0.5], phase="0.5"),
    TypeError,
    "ViaPoint.phase",
)
row(
    "condition_on_via_points(variance of 3 for 2 dims)",
    lambda: model().condition_on_via_points(
        [tp.ViaPoint("object", [0.5, 0.5], phase=1.0, variance=[0.1] * 3)]
    ),
    ValueError,
    r"via_points\[0\].variance must be a number or 2 numbers",
)
row(
    "condition_on_via_points(value batches 3 and 4)",
    lambda: model().condition_on_via_points(
        [
            tp.ViaPoint("object", torch.zeros(3, 2), phase=1.0),
            tp.ViaPoint("robot", torch.zeros(4, 1), phase=0.5),
        ]
    ),
    ValueError,
    r"value batches.*via_points\[0\] \(3,\), via_points\[1\] \(4,\)",
)


def _small_task(**kw) -> tp.Task:
    fields = dict(
        blocks={"robot": 1, "object": 2},
        robot="robot",
        goal=("object", (0, 1)),
        goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]], dtype=F64),
        n_steps=50,
        demonstrate=lambda goal: demos()[0],
    )
    return tp.Task(**{**fields, **kw})


row(
    "Task(goal_bounds=+-1e308)",
    lambda: _small_task(goal_bounds=torch.tensor([[-1e308] * 2, [1e308] * 2], dtype=F64)),
    ValueError,
    "Task.goal_bounds: the box's width .* overflows",
)
row(
    "Task(limit_policy='squash')",
    lambda: _small_task(limit_policy="squash"),
    ValueError,
    "Task.limit_policy",
)
row(
    "learn(seed=-1)",
    lambda: active.learn(_small_task(), demos(), "imitation", 1, seed=-1),
    ValueError,
    r"^seed must be an integer >= 0; got -1$",
)
row(
    "limits.check_motion(policy='squash')",
    lambda: tp.limits.check_motion(torch.zeros(3, 1), 0.1, policy="squash"),
    ValueError,
    "policy",
)
if not torch.cuda.is_available():

    def _maximize_on_default_cuda():
        with torch.device("cuda"):
            optim.maximize(_sphere, [[0.0, 0.0], [1.0, 1.0]])

    row(
        "optim.maximize(bounds on the default device cuda)",
        _maximize_on_default_cuda,
        ValueError,
        "bounds.*CUDA.*is_available",
    )
row(
    "optim.maximize(bounds on meta)",
    lambda: optim.maximize(_sphere, torch.zeros(2, 2, device="meta")),
    ValueError,
    "bounds.*meta",
)
# end of issue 28 ------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------- RBFBasis
for v in (0, -1, 2.5, "5", None, True, float("nan")):
    row(f"RBFBasis(n_basis={v!r})", lambda v=v: tp.RBFBasis(v, 50), ValueError, "n_basis")
for v in (1, 0, -5, 2.5, "x", None, True):
    row(f"RBFBasis(n_steps={v!r})", lambda v=v: tp.RBFBasis(5, v), ValueError, "n_steps")
for v, e in (
    (-1.0, ValueError),
    (float("nan"), ValueError),
    (float("inf"), ValueError),
    ("a", TypeError),
    (None, TypeError),
    (True, TypeError),
    ([1e-3], TypeError),
):
    row(f"RBFBasis(ridge={v!r})", lambda v=v: tp.RBFBasis(5, 50, ridge=v), e, "ridge")
for v, e in (
    (0.0, ValueError),
    (-1.0, ValueError),
    (float("nan"), ValueError),
    (float("inf"), ValueError),
    ("w", TypeError),
    (True, TypeError),
):
    row(f"RBFBasis(width={v!r})", lambda v=v: tp.RBFBasis(5, 50, width=v), e, "width")
for v in (torch.int64, torch.int32, torch.bool, torch.complex128, "float64", np.float64, 64):
    row(f"RBFBasis(dtype={v!r})", lambda v=v: tp.RBFBasis(5, 50, dtype=v), TypeError, "dtype")
if not torch.cuda.is_available():
    for v in ("cuda", "cuda:0", torch.device("cuda")):
        row(
            f"RBFBasis(device={v!r})",
            lambda v=v: tp.RBFBasis(5, 50, device=v),
            ValueError,
            "device.*CUDA",
        )
for v in ("nonsense", "gpu", 3.5):
    row(f"RBFBasis(device={v!r})", lambda v=v: tp.RBFBasis(5, 50, device=v), ValueError, "device")
for v, e, p in (
    ("middle", ValueError, "centers"),
    (torch.zeros(4, dtype=F64), ValueError, "centers"),
    (torch.full((5,), float("nan"), dtype=F64), ValueError, "centers"),
    (torch.zeros(5, 2, dtype=F64), ValueError, "centers"),
    (["a"] * 5, TypeError, "centers"),
    (torch.zeros(5, dtype=torch.bool), TypeError, "centers"),
):
    row(
        f"RBFBasis(centers={type(v).__name__}:{getattr(v, 'shape', v)!r})",
        lambda v=v: tp.RBFBasis(5, 50, centers=v),
        e,
        p,
    )
row(
    "RBFBasis(ridge=0, coincident centres)",
    lambda: tp.RBFBasis(5, 50, ridge=0, centers=torch.zeros(5, dtype=F64)),
    ValueError,
    "ridge",
)
row(
    "RBFBasis(ridge=0, centres far away)",
    lambda: tp.RBFBasis(
        5, 50, ridge=0, centers=torch.full((5,), 1e6, dtype=F64) + torch.arange(5.0)
    ),
    ValueError,
    "ridge",
)

for v, e, p in (
    (torch.zeros(50), ValueError, "trajectories"),
    (torch.zeros(2, 49, 3), ValueError, "50 time steps"),
    (torch.zeros(0, 50, 3), ValueError, "trajectories.*empty"),
    (torch.zeros(2, 50, 0), ValueError, "trajectories.*empty"),
    (torch.full((2, 50, 3), float("nan")), ValueError, "trajectories.*NaN"),
    (torch.full((2, 50, 3), float("inf")), ValueError, "trajectories.*infinite"),
    ("traj", TypeError, "trajectories"),
    (None, TypeError, "trajectories"),
    (torch.zeros(2, 50, 3, dtype=torch.bool), TypeError, "trajectories"),
    (torch.zeros(2, 50, 3, dtype=torch.complex128), TypeError, "trajectories"),
    ([[["a"]]], TypeError, "trajectories"),
):
    row(
        f"basis.fit({getattr(v, 'shape', v)!r}:{getattr(v, 'dtype', '')})",
        lambda v=v: basis().fit(v),
        e,
        p,
    )
for v, e, p in (
    (torch.zeros(7), ValueError, "weights.*multiple of n_basis"),
    ("w", TypeError, "weights"),
    (None, TypeError, "weights"),
    (torch.zeros(10, dtype=torch.bool), TypeError, "weights"),
):
    row(f"basis.trajectory({getattr(v, 'shape', v)!r})", lambda v=v: basis().trajectory(v), e, p)
for kwargs, e, p in (
    (dict(times=True, dims=[0], n_dims=3), TypeError, "times"),
    (dict(times=1.5, dims=[0], n_dims=3), TypeError, "times"),
    (dict(times=[50], dims=[0], n_dims=3), ValueError, "times"),
    (dict(times=[1, 1], dims=[0], n_dims=3), ValueError, "times"),
    (dict(times=[], dims=[0], n_dims=3), ValueError, "times"),
    (dict(times=[-1], dims=[3], n_dims=3), ValueError, "dims"),
    (dict(times=[-1], dims=True, n_dims=3), TypeError, "dims"),
    (dict(times=[-1], dims=[0.5], n_dims=3), TypeError, "dims"),
    (dict(times=[-1], dims=[0], n_dims=0), ValueError, "n_dims"),
    (dict(times=[-1], dims=[0], n_dims=2.5), ValueError, "n_dims"),
):
    row(f"basis.via_point_map({kwargs})", lambda k=kwargs: basis().via_point_map(**k), e, p)


# ------------------------------------------------------------------------------ BayesianProMP
def promp(**kwargs):
    return tp.BayesianProMP(kwargs.pop("basis", basis()), **kwargs)


for v, e, p in (
    ([("robot", 7), ("object", 3), ("robot", 2)], ValueError, "blocks.*repeated.*robot"),
    ([("a", 1), ("a", 1)], ValueError, "blocks.*repeated"),
    ({}, ValueError, "blocks"),
    ({"robot": 0}, ValueError, "blocks"),
    ({"robot": -2}, ValueError, "blocks"),
    ({"robot": 2.5}, ValueError, "blocks"),
    ({"robot": True}, ValueError, "blocks"),
    ({1: 3}, TypeError, "blocks"),
    ({"robot": "7"}, ValueError, "blocks"),
):
    row(f"BayesianProMP(blocks={v!r})", lambda v=v: promp(blocks=v), e, p)
for v in (0, -1, 2.5, "3", True):
    row(
        f"BayesianProMP(n_components={v!r})",
        lambda v=v: promp(n_components=v),
        ValueError,
        "n_components",
    )
for v in (None, "basis", 5, np.zeros(3)):
    row(
        f"BayesianProMP(basis={type(v).__name__})",
        lambda v=v: tp.BayesianProMP(v),
        TypeError,
        "basis",
    )
row(
    "BayesianProMP(unknown bgmm option)", lambda: promp(not_an_option=1), TypeError, "not_an_option"
)

for v, e, p in (
    (torch.zeros(4, 50, 2), ValueError, "trajectories|dimensions|blocks"),
    (torch.zeros(4, 49, 3), ValueError, "trajectories.*50"),
    (torch.full((4, 50, 3), float("nan")), ValueError, "trajectories.*NaN"),
    ("demos", TypeError, "trajectories"),
    (None, TypeError, "trajectories"),
):
    row(
        f"BayesianProMP.fit({getattr(v, 'shape', v)!r})",
        lambda v=v: promp(blocks={"robot": 1, "object": 2}).fit(v),
        e,
        p,
    )
row(
    "BayesianProMP.goal_policy before fit",
    lambda: promp(blocks={"robot": 1, "object": 2}).goal_policy(
        GOAL, tp.Goal("object", (0, 1)), "robot"
    ),
    Exception,
    "fit",
)

# issue 28: BayesianGMM.fit
for v, e, p in (
    ([[1.0, 2.0], [3.0]], ValueError, r"X must be a rectangular array.*different lengths \[1, 2\]"),
    ([[1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0]], ValueError, "X must be a rectangular array"),
    ("abc", TypeError, "X must be an array.*got a str"),
    (b"ab", TypeError, "X must be an array"),
    ([], ValueError, "X is an empty list"),
    ((), ValueError, "X is an empty tuple"),
    (np.zeros((0, 5, 3)), ValueError, r"X is an empty batch \(shape \(0, 5, 3\)\)"),
    (torch.zeros(0, 5, 3, dtype=F64), ValueError, r"X is an empty batch.*B >= 1"),
    (torch.zeros(0, 3, dtype=F64), ValueError, "X must hold at least 2 samples"),
    ([["a", "b"], ["c", "d"]], TypeError, "X must hold numbers"),
):
    row(
        f"BayesianGMM.fit({type(v).__name__}:{getattr(v, 'shape', v)!r})",
        lambda v=v: tp.BayesianGMM(n_components=1).fit(v),
        e,
        p,
    )

for v, e in (
    (1.5, TypeError),
    (True, TypeError),
    ("end", TypeError),
    (None, TypeError),
    (10**6, ValueError),
    ([10**6], ValueError),
    ([1, 1], ValueError),
    ([], ValueError),
    ([0.5], TypeError),
    (-51, ValueError),
):
    row(
        f"condition_on_goal(Goal(step={v!r}))",
        lambda v=v: model().condition_on_goal(GOAL, tp.Goal("object", (0, 1), step=v), "robot"),
        e,
        "step",
    )
for spec, e, p in (
    ((dict(block="can"), "robot"), ValueError, "block 'can'.*valid"),
    ((dict(), "arm"), ValueError, "output 'arm'.*valid"),
    ((dict(block="robot"), "robot"), ValueError, "output must differ|dims"),
    ((dict(dims=(0, 5)), "robot"), ValueError, "dims"),
    ((dict(dims=(0, 0)), "robot"), ValueError, "dims"),
    ((dict(dims=True), "robot"), TypeError, "dims"),
    ((dict(dims=()), "robot"), ValueError, "dims"),
):
    row(
        f"condition_on_goal(Goal({spec[0]}), {spec[1]!r})",
        lambda g=spec[0], o=spec[1]: model().condition_on_goal(
            GOAL, tp.Goal(**{"block": "object", "dims": (0, 1), **g}), o
        ),
        e,
        p,
    )
row(
    "condition_on_goal(part='most')",
    lambda: model().condition_on_goal(GOAL, tp.Goal("object", (0, 1)), "robot", part="most"),
    ValueError,
    "part",
)
row(
    "condition_on_goal(Goal) without output",
    lambda: model().condition_on_goal(GOAL, tp.Goal("object", (0, 1))),
    TypeError,
    "output",
)
row(
    "condition_on_goal(no goal)",
    lambda: model().condition_on_goal(GOAL, "object"),
    TypeError,
    "Goal",
)
for v, e, p in (
    (torch.zeros(1, 3, dtype=F64), ValueError, r"values must have shape \(\.\.\., 2\)"),
    (torch.zeros(0, 2, dtype=F64), ValueError, "values.*empty"),
    (torch.tensor([[float("nan"), 0.0]]), ValueError, "values.*NaN"),
    (torch.tensor([[float("inf"), 0.0]]), ValueError, "values.*infinite"),
    ("here", TypeError, "values"),
    (None, TypeError, "values"),
    (object(), TypeError, "values"),
    (torch.tensor([[True, False]]), TypeError, "values"),
    (torch.zeros((), dtype=F64), ValueError, "values"),
):
    row(
        f"condition_on_goal(goal={getattr(v, 'shape', v)!r})",
        lambda v=v: model().condition_on_goal(v, tp.Goal("object", (0, 1)), "robot"),
        e,
        p,
    )
for v in (-1, 0, 2.5, True, "20", None):
    row(
        f"map_weights(n_iter={v!r})",
        lambda v=v: model().map_weights(GOAL, tp.Goal("object", (0, 1)), "robot", n_iter=v),
        ValueError,
        "n_iter",
    )
    row(
        f"map_trajectory(n_iter={v!r})",
        lambda v=v: model().map_trajectory(GOAL, tp.Goal("object", (0, 1)), "robot", n_iter=v),
        ValueError,
        "n_iter",
    )
for v, e, p in (
    (torch.zeros(0, 2, dtype=F64), ValueError, "goals?.*(n >= 1|empty)"),
    (torch.zeros(2, dtype=F64), ValueError, r"goals must have shape \(n, 2\)"),
    (torch.zeros(2, 3, dtype=F64), ValueError, r"goals must have shape \(n, 2\)"),
    (torch.zeros(1, 1, 2, dtype=F64), ValueError, r"goals must have shape \(n, 2\)"),
    (torch.tensor([[float("nan"), 0.0]], dtype=F64), ValueError, "goal.*NaN"),
    ("xy", TypeError, "goals"),
    (None, TypeError, "goals"),
    (torch.tensor([[True, True]]), TypeError, "goals"),
):
    row(
        f"goal_policy({getattr(v, 'shape', v)!r})",
        lambda v=v: model().goal_policy(v, tp.Goal("object", (0, 1)), "robot"),
        e,
        p,
    )
for v in ("can", "", 3):
    row(f"marginal({v!r})", lambda v=v: model().marginal(v), ValueError, "block")


def _load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tp.BayesianProMP.load(path)


for v, e, p in (
    (123, TypeError, "path"),
    (None, TypeError, "path"),
    (["a"], TypeError, "path"),
    ("/nonexistent/model.safetensors", FileNotFoundError, "no model file.*nonexistent"),
    (DATA, ValueError, "folder"),
):
    row(f"BayesianProMP.load({v!r})", lambda v=v: _load(v), e, p)


def _damaged_model(tmp: Path, how: str) -> Path:
    data = (DATA / "promp_written_before_hashes.safetensors").read_bytes()
    path = tmp / f"{how}.safetensors"
    if how == "empty":
        path.write_bytes(b"")
    elif how == "text":
        path.write_text("not a model")
    elif how.startswith("cut"):
        path.write_bytes(data[: int(how[3:])])
    elif how == "huge_header":
        path.write_bytes((2**40).to_bytes(8, "little") + data[8:])
    return path


for how in ("empty", "text", "cut4", "cut8", "cut100", "cut2000", "cut7000", "huge_header"):
    row(
        f"BayesianProMP.load(<{how}>)",
        lambda how=how: ("tmp", _damaged_model, how),
        ValueError,
        f"{how}.safetensors",
    )


# ----------------------------------------------------------------------------- distributions
row(
    "MultivariateStudentT(5., np.zeros(3), np.eye(3)) works or names",
    lambda: (
        tp.MultivariateStudentT(5.0, np.zeros(3), np.eye(3)).log_prob(torch.zeros(3, dtype=F64))
        + float("nan")
    ),
    "ok_or_named",
    "",
)
for kwargs, e, p in (
    (dict(df=-1.0), ValueError, "df"),
    (dict(df=0.0), ValueError, "df"),
    (dict(df=float("nan")), ValueError, "df"),
    (dict(loc=torch.zeros(2, dtype=F64)), ValueError, "loc|scale_tril"),
    (dict(scale_tril=-torch.eye(3, dtype=F64)), ValueError, "scale_tril"),
    (dict(scale_tril=torch.ones(3, 3, dtype=F64)), ValueError, "scale_tril"),
    (dict(scale_tril=torch.zeros(3, 3, dtype=F64)), ValueError, "scale_tril"),
    (dict(scale_tril=torch.eye(3, dtype=F64) * float("nan")), ValueError, "scale_tril"),
    (dict(loc="x"), TypeError, "loc"),
    (dict(scale_tril="x"), TypeError, "scale_tril"),
):

    def _st(k=kwargs):
        args = dict(
            df=torch.tensor(5.0, dtype=F64),
            loc=torch.zeros(3, dtype=F64),
            scale_tril=torch.eye(3, dtype=F64),
        )
        args.update(k)
        return tp.MultivariateStudentT(args["df"], args["loc"], args["scale_tril"])

    row(f"MultivariateStudentT({kwargs})", _st, e, p)
for v, e, p in (
    (torch.zeros(2, dtype=F64), ValueError, "value|event|3"),
    ("x", (TypeError, ValueError), "value"),
):
    row(
        f"MultivariateStudentT.log_prob({getattr(v, 'shape', v)!r})",
        lambda v=v: student().log_prob(v),
        e,
        p,
    )
for kwargs, e, p in (
    (dict(weights=torch.tensor([0.5, 0.6], dtype=F64)), ValueError, "weights"),
    (dict(weights=torch.tensor([-0.5, 1.5], dtype=F64)), ValueError, "weights"),
    (dict(weights=torch.tensor([0.5, float("nan")], dtype=F64)), ValueError, "weights"),
    (dict(df=torch.tensor([5.0, -1.0], dtype=F64)), ValueError, "df"),
    (dict(loc=torch.zeros(3, 3, dtype=F64)), ValueError, "loc|components|shape"),
    (dict(scale_tril=torch.ones(2, 3, 3, dtype=F64)), ValueError, "scale_tril"),
):

    def _mix(k=kwargs):
        args = dict(
            weights=torch.tensor([0.4, 0.6], dtype=F64),
            df=torch.tensor([5.0, 7.0], dtype=F64),
            loc=torch.zeros(2, 3, dtype=F64),
            scale_tril=torch.eye(3, dtype=F64).expand(2, 3, 3),
        )
        args.update(k)
        return tp.StudentTMixture(args["weights"], args["df"], args["loc"], args["scale_tril"])

    row(f"StudentTMixture({list(kwargs)})", _mix, e, p)
for v, e in (
    ("x", TypeError),
    (-1.0, ValueError),
    (float("nan"), ValueError),
    (float("inf"), ValueError),
    (None, TypeError),
):
    row(
        f"mixture.affine(noise={v!r})",
        lambda v=v: mixture().affine(torch.eye(3, dtype=F64), noise=v),
        e,
        "noise",
    )
for v, e, p in (
    (torch.zeros(2, 4, dtype=F64), ValueError, "A"),
    ("A", TypeError, "A"),
    (torch.full((2, 3), float("nan"), dtype=F64), ValueError, "A"),
):
    row(f"mixture.affine(A={getattr(v, 'shape', v)!r})", lambda v=v: mixture().affine(v), e, p)
for idx, e in (
    ([3], ValueError),
    ([0, 0], ValueError),
    ([], ValueError),
    ([0.5], TypeError),
    (True, TypeError),
):
    row(f"mixture.marginal({idx!r})", lambda i=idx: mixture().marginal(i), e, "idx|dims|index")
row(
    "mixture.condition(value wrong size)",
    lambda: mixture().condition([2], torch.zeros(2, dtype=F64)),
    ValueError,
    "value|shape|x",
)


# ----------------------------------------------------------------------------------- entropy
for v in (object(), "dist", None, 3.0):
    row(
        f"entropy.monte_carlo({type(v).__name__})",
        lambda v=v: entropy.monte_carlo(v, 100),
        TypeError,
        "dist",
    )
for v in (1, 0, -3, 2.5, True, "100"):
    row(
        f"entropy.monte_carlo(n_samples={v!r})",
        lambda v=v: entropy.monte_carlo(gmm(), v),
        ValueError,
        "n_samples",
    )
for v in (0, -1, 1.5):
    row(
        f"entropy.monte_carlo(chunk_size={v!r})",
        lambda v=v: entropy.monte_carlo(gmm(), 10, chunk_size=v),
        ValueError,
        "chunk_size",
    )
for v in (0.0, 1.0, -0.5, 1.5, float("nan")):
    row(
        f"entropy.lower_bound(alpha={v!r})",
        lambda v=v: entropy.lower_bound(gmm(), alpha=v),
        ValueError,
        "alpha",
    )
row(
    "entropy.lower_bound(alpha='x')",
    lambda: entropy.lower_bound(gmm(), alpha="x"),
    (TypeError, ValueError),
    "alpha",
)


# ------------------------------------------------------------------------------------- optim
for v, e, p in (
    (torch.tensor([[False, False], [True, True]]), TypeError, "bounds.*boolean"),
    (np.array([[False, False], [True, True]]), TypeError, "bounds.*boolean"),
    ([[False, False], [True, True]], TypeError, "bounds.*boolean"),
    (torch.zeros(3, 2, dtype=F64), ValueError, "bounds"),
    (torch.tensor([[1.0, 1.0], [0.0, 0.0]], dtype=F64), ValueError, "bounds"),
    (torch.tensor([[0.0, float("nan")], [1.0, 1.0]], dtype=F64), ValueError, "bounds"),
    (torch.zeros(2, 0, dtype=F64), ValueError, "bounds"),
    ("box", TypeError, "bounds"),
    (None, TypeError, "bounds"),
    (torch.zeros(2, dtype=F64), ValueError, "bounds"),
):
    row(
        f"optim.maximize(bounds={getattr(v, 'shape', v)!r}:{getattr(v, 'dtype', type(v).__name__)})",
        lambda v=v: optim.maximize(_sphere, v),
        e,
        p,
    )
for v in ("adam", "", None):
    row(
        f"optim.maximize(method={v!r})",
        lambda v=v: optim.maximize(_sphere, BOX, method=v),
        ValueError,
        "method",
    )
for v in (-1, 2.5, "0", True):
    row(
        f"optim.maximize(seed={v!r})",
        lambda v=v: optim.maximize(_sphere, BOX, seed=v),
        ValueError,
        "seed",
    )
row(
    "optim.maximize(unknown option)",
    lambda: optim.maximize(_sphere, BOX, n_restart=3),
    TypeError,
    "n_restart",
)


# ------------------------------------------------------------------------------------ active
for v, e in (
    (torch.full((1,), -1.0, dtype=F64), ValueError),
    (torch.zeros(1, dtype=F64), ValueError),
    (torch.full((1,), float("nan"), dtype=F64), ValueError),
    ("fast", TypeError),
):
    row(
        f"active.rate_limit(max_step={getattr(v, 'tolist', lambda: v)()!r})",
        lambda v=v: active.rate_limit(torch.zeros(5, 1, dtype=F64), v),
        e,
        "max_step",
    )
for v, e in (
    ("x", (TypeError, ValueError)),
    (0.0, ValueError),
    (1.0, ValueError),
    (-1.0, ValueError),
    (float("nan"), ValueError),
):
    row(
        f"ImitationObjective(alpha={v!r})",
        lambda v=v: active.ImitationObjective(model(), TASK, alpha=v),
        e,
        "alpha",
    )


# ------------------------------------------------------------------------------- experiments
def settings(**kw):
    return ex.settings_for(kw.pop("figure", "fig4"), **kw)


for key, values in {
    "n_reps": (0, -1, 2.5, True, "3"),
    "task_grid": (0, -2, 2.5, "5"),
    "ee_grid": (0, 1.5),
    "seed": (-1, 1.5, "0", True),
    "eval_every": (0, 2.5),
    "n_iterations": (-1, 2.5),
    "n_basis": (0, 2.5),
    "n_extra_demos": (-1, 0.5),
}.items():
    for v in values:
        row(f"settings_for({key}={v!r})", lambda k=key, v=v: settings(**{k: v}), ValueError, key)
for kwargs, p in (
    (dict(figure="fig9"), "figure"),
    (dict(figure="fig1"), "figure"),
    (dict(optimizer="adam"), "optimizer"),
    (dict(strategies=("il_greedy",)), "strategies"),
    (dict(beta=-1.0), "beta"),
    (dict(density="sqrt"), "density"),
    (dict(alpha=1.0), "alpha"),
    (dict(alpha=0.0), "alpha"),
    (dict(p_intrinsic=1.5), "p_intrinsic"),
    (dict(p_intrinsic=-0.1), "p_intrinsic"),
):
    row(f"settings_for({kwargs})", lambda k=kwargs: settings(**k), ValueError, p)
for kwargs, e, p in (
    (dict(backend="dask"), ValueError, "backend"),
    (dict(jobs=0), ValueError, "jobs"),
    (dict(jobs=1.5), ValueError, "jobs"),
    (dict(jobs="2"), ValueError, "jobs"),
    (dict(stop_after=-1), ValueError, "stop_after"),
    (dict(stop_after=0.5), ValueError, "stop_after"),
    (dict(isolate="yes"), TypeError, "isolate"),
):
    row(f"run_tasks({kwargs})", lambda k=kwargs: ex.run_tasks([], **k), e, p)
for v in ("fig0", "fig9", "", "FIG4"):
    row(
        f"reproduce({v!r})",
        lambda v=v: ex.reproduce(v, out="unused-out-folder"),
        ValueError,
        "figure",
    )


# ------------------------------------------------------------------------------------- sim
def _sim():
    pytest.importorskip("pybullet")
    import torchpromp.sim as sim

    return sim


for v, e, p in (
    (123, TypeError, "name"),
    (None, TypeError, "name"),
    (1.5, TypeError, "name"),
    (b"small", TypeError, "name"),
    ("medium", ValueError, "name.*full"),
    ("/nonexistent/db.npz", ValueError, "no database file"),
):
    row(f"load_database({v!r})", lambda v=v: _sim().load_database(v), e, p)
for v, e, p in (
    ([100], ValueError, "index.*out of range"),
    ([-25], ValueError, "index.*out of range"),
    (np.ones(3, dtype=bool), ValueError, "index.*mask"),
    ([0.5], TypeError, "index"),
):
    row(f"db.subset({v!r})", lambda v=v: small_db().subset(v), e, p)
for kwargs, p in (
    (dict(n_place=-1, n_throw=1), "n_place"),
    (dict(n_place=1, n_throw=1.5), "n_throw"),
    (dict(n_place=0, n_throw=0), "at least 1"),
    (dict(n_place=1, n_throw=1, chunk_size=-1), "chunk_size"),
):
    row(
        f"generate_database({kwargs})",
        lambda k=kwargs: _sim().generate_database(**k, progress=False),
        ValueError,
        p,
    )
for v, p in (
    (np.zeros((3, 7)), "joint_trajs"),
    (np.zeros((2, 3, 6)), "joint_trajs"),
    (np.full((1, 3, 7), np.nan), "joint_trajs"),
):
    row(f"rollout_many({v.shape})", lambda v=v: _sim().rollout_many(v, n_workers=1), ValueError, p)
row(
    "rollout_many(n_workers=0)",
    lambda: _sim().rollout_many(np.zeros((1, 639, 7)), n_workers=0),
    ValueError,
    "n_workers",
)


# ------------------------------------------------------------- issue 28: files and processes
# (errors raised inside a repetition's worker process: tests/test_robust_runs.py)
def _in_tmp(fn):
    """A row's call that runs ``fn(folder)`` in a fresh temporary folder."""

    def call():
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            return fn(Path(folder))

    return call


def _full_disk(fn):
    """``fn(folder)`` with every atomic write failing as on a full disk (``EFBIG`` at fsync)."""
    import errno
    import os
    from unittest import mock

    def fsync(fd):
        raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))

    def call(folder: Path):
        with mock.patch("torchpromp._io.os.fsync", fsync):
            return fn(folder)

    return _in_tmp(call)


def _saved_demos() -> "tp.demos.Demonstrations":
    return tp.demos.Demonstrations(
        [np.zeros((5, 2)), np.ones((7, 2))],
        [np.linspace(0, 1, 5), np.linspace(0, 2, 7)],
        ["arm.0", "arm.1"],
    )


def _npz(folder: Path, how: str) -> Path:
    path = tp.demos.save_npz(folder / f"{how}.npz", _saved_demos())
    if how.startswith("cut"):
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * float(how[3:]))])
    elif how in ("objects", "strings"):
        with np.load(path) as data:
            arrays = dict(data)
        arrays["demo_0"] = (
            np.array([[1.0, "a"]], dtype=object) if how == "objects" else np.array([["a", "b"]] * 5)
        )
        np.savez(path, **arrays)
    return path


def _crafted_model(folder: Path, how: str) -> Path:
    """A saved model edited as an attacker would, with its content hashes recomputed."""
    import json

    from safetensors import safe_open
    from safetensors.torch import save_file

    from torchpromp import model_file

    with safe_open(str(model().save(folder / "m.safetensors")), framework="pt") as f:
        meta, tensors = dict(f.metadata()), {k: f.get_tensor(k) for k in list(f.keys())}
    config = json.loads(meta["config"])
    if how == "huge_basis":
        config["basis"].update(n_basis=10**4, n_steps=10**6)
    elif how == "n_components_x":
        config["bgmm"]["params"]["n_components"] = "x"
    elif how == "int_weights":
        tensors["weights"] = tensors["weights"].to(torch.int64)
    elif how == "wrong_means":
        tensors["bgmm.means_"] = tensors["bgmm.means_"][..., :-3].contiguous()
    elif how == "negative_precision":
        tensors["bgmm.mean_precision_"] = -tensors["bgmm.mean_precision_"]
    meta["config"] = json.dumps(config)
    meta["integrity"] = json.dumps(model_file._integrity_record(meta["config"], tensors))
    path = folder / f"{how}.safetensors"
    save_file(tensors, str(path), metadata=meta)
    return path


def _csv(folder: Path, data: bytes) -> Path:
    path = folder / "latin1.csv"
    path.write_bytes(data)
    return path


row(
    "BayesianProMP.save on a full disk",
    _full_disk(lambda f: model().save(f / "m.safetensors")),
    OSError,
    r"File too large: '.*m\.safetensors'",
)
row(
    "save_npz on a full disk",
    _full_disk(lambda f: tp.demos.save_npz(f / "d.npz", _saved_demos())),
    OSError,
    r"File too large: '.*d\.npz'",
)
row(
    "save_csv_folder on a full disk",
    _full_disk(lambda f: tp.demos.save_csv_folder(f, _saved_demos())),
    OSError,
    r"File too large: '.*demo_000\.csv'",
)
row(
    "write_json (the CLI's outputs) on a full disk",
    _full_disk(lambda f: ex.write_json(f / "fig4.json", {})),
    OSError,
    r"File too large: '.*fig4\.json'",
)
row(
    "load_csv(<Latin-1 file>)",
    _in_tmp(lambda f: tp.demos.load_csv(_csv(f, "time,arm.0\n0,caf\xe9\n".encode("latin-1")))),
    ValueError,
    r"latin1\.csv: not UTF-8 text .* save the file as UTF-8",
)
for how in ("cut0.5", "cut0.9", "cut0.99", "cut0.0"):
    row(
        f"load_npz(<{how}>)",
        _in_tmp(lambda f, how=how: tp.demos.load_npz(_npz(f, how))),
        ValueError,
        rf"{how}\.npz: .*(truncated|damaged)",
    )
row(
    "load_npz(<object array>)",
    _in_tmp(lambda f: tp.demos.load_npz(_npz(f, "objects"))),
    ValueError,
    r"objects\.npz: array 'demo_0' holds Python objects",
)
row(
    "load_npz(<text trajectory>)",
    _in_tmp(lambda f: tp.demos.load_npz(_npz(f, "strings"))),
    ValueError,
    r"strings\.npz: array 'demo_0' has dtype <U1; expected numbers",
)


def _folder_with_a_stray_file(folder: Path) -> Path:
    for name, text in (
        ("0_stray.csv", "time,x\n0,1\n1,2\n"),
        ("demo_000.csv", "time,arm.0\n0,1\n1,2\n"),
        ("demo_001.csv", "time,arm.0\n0,3\n1,4\n"),
    ):
        (folder / name).write_text(text)
    return folder


row(
    "load_csv_folder(<a stray CSV sorting first>)",
    _in_tmp(lambda f: tp.demos.load_csv_folder(_folder_with_a_stray_file(f))),
    ValueError,
    r"0_stray\.csv, line 1: columns \['x'\] differ from demo_000",
)
for how, p in (
    ("huge_basis", r"config fields 'basis.n_basis' \* 'basis.n_steps' = 10000 \* 1000000"),
    ("n_components_x", r"config field 'bgmm.params.n_components' must be an integer >= 1; got 'x'"),
    ("int_weights", r"tensor 'weights' has dtype I64; expected one of F64, F32"),
    ("wrong_means", r"tensor 'bgmm.means_' has shape \(1, \d+, 12\); expected \(B, K, 15\)"),
    ("negative_precision", r"tensor 'bgmm.mean_precision_' must be > 0"),
):
    row(
        f"load a crafted model file ({how}, hashes recomputed)",
        _in_tmp(lambda f, how=how: _load(_crafted_model(f, how))),
        ValueError,
        rf"{how}\.safetensors: {p}",
    )


# ------------------------------------------------------------------------------------- run
@pytest.mark.parametrize(
    "name, call, exc, pattern", ROWS, ids=[re.sub(r" at 0x[0-9a-fA-F]+", "", r[0]) for r in ROWS]
)
def test_bad_input_is_named(name, call, exc, pattern, tmp_path):
    if exc == "ok_or_named":  # accepted (numpy inputs converted) or rejected with a named error
        try:
            call()
        except (TypeError, ValueError) as err:
            assert re.search("loc|scale_tril|df", str(err)), err
        return
    if name.startswith("BayesianProMP.load(<"):  # rows that need a damaged file
        _, make, how = call()
        with pytest.raises(exc) as info:
            _load(make(tmp_path, how))
    else:
        with pytest.raises(exc) as info:
            call()
    assert re.search(pattern, str(info.value)), f"{type(info.value).__name__}: {info.value}"


# ---------------------------------------------------------------------------------------- CLI
CLI_ROWS = [
    (["reproduce", "fig9"], "figure"),
    (["reproduce", "fig0"], "figure"),
    (["reproduce", "FIG4"], "figure"),
    (["reproduce", ""], "figure"),
    (["reproduce"], "figure"),
    (["reproduce", "fig4", "--optimizer", "adam"], "optimizer"),
    (["reproduce", "fig4", "--optimizer", ""], "optimizer"),
    (["reproduce", "fig4", "--backend", "dask"], "backend"),
    (["reproduce", "fig4", "--backend", "RAY"], "backend"),
    (["reproduce", "fig4", "--reps", "0"], "--reps"),
    (["reproduce", "fig4", "--reps", "-3"], "--reps"),
    (["reproduce", "fig4", "--reps", "x"], "--reps"),
    (["reproduce", "fig4", "--reps", "2.5"], "--reps"),
    (["reproduce", "fig4", "--jobs", "0"], "--jobs"),
    (["reproduce", "fig4", "--jobs", "many"], "--jobs"),
    (["reproduce", "fig4", "--eval-every", "0"], "--eval-every"),
    (["reproduce", "fig4", "--eval-every", "x"], "--eval-every"),
    (["reproduce", "fig4", "--seed", "-1"], "--seed"),
    (["reproduce", "fig4", "--seed", "x"], "--seed"),
    (["reproduce", "fig4", "--bogus"], "--bogus"),
    (["reproduce", "fig4", "--reps"], "--reps"),
    (["reproduce", "fig4", "extra"], "extra"),
    (["reproduce", "fig4", "--quick=maybe"], "quick"),
    (["reprodcue", "fig4"], "reprodcue"),
    (["--bogus"], "--bogus"),
    (["demo", "--iterations", "0"], "--iterations"),
    (["demo", "--iterations", "x"], "--iterations"),
    (["demo", "--seed", "x"], "--seed"),
    (["demo", "--bogus"], "--bogus"),
]
# issue 28: files and processes
CLI_ROWS += [
    (["run", "--out", "/proc/nope"], "--out"),
    (["run", "--out", "/dev/null/sub"], "--out"),
]


@pytest.mark.parametrize("args, word", CLI_ROWS, ids=[" ".join(a) or "<none>" for a, _ in CLI_ROWS])
def test_cli_mistake_is_one_line_exit_2(args, word, tmp_path):
    out = (
        []
        if "--out" in args or args[:1] not in (["reproduce"], ["demo"])
        else ["--out", str(tmp_path)]
    )
    result = CliRunner().invoke(app, args + out)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert word.lower() in lines[0].lower(), lines[0]


@pytest.mark.parametrize("command", ["reproduce fig4", "demo --synthetic"])
@pytest.mark.parametrize("where", ["existing_file", "under_a_file"])
def test_cli_out_that_cannot_be_a_folder(tmp_path, command, where):
    target = tmp_path / "taken"
    target.write_text("a file")
    out = target if where == "existing_file" else target / "sub"
    result = CliRunner().invoke(app, command.split() + ["--out", str(out)])
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "--out" in lines[0] and str(out) in lines[0]


def test_cli_missing_optional_dependency_names_the_extra(monkeypatch):
    import torchpromp.experiments as experiments

    def needs_pybullet(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'pybullet'", name="pybullet")

    monkeypatch.setattr(experiments, "reproduce", needs_pybullet)
    result = CliRunner().invoke(app, ["reproduce", "fig1", "--quick", "--out", "unused-out"])
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and lines == [
        "torchpromp: error: this needs the optional dependency "
        "pybullet: pip install 'torchpromp[sim]'"
    ], result.output


def test_cli_console_script_prints_one_line(tmp_path):
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "torchpromp.cli", "reproduce", "fig9"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2
    assert done.stdout == "" and done.stderr.strip().count("\n") == 0 and "figure" in done.stderr


def test_table_size():
    assert len(ROWS) + len(CLI_ROWS) + 4 + 1 >= 300, len(ROWS) + len(CLI_ROWS)
