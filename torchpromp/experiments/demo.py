"""``torchpromp demo``: a short active-learning session, printed as a table and saved as a figure.

With the simulator: 2 random demonstrations from the small database, then a few iterations of
Alg 3 (active imitation vs active intrinsic motivation), the task cost on a 5×5 goal grid after
each. Without it (``synthetic=True`` or pybullet missing): active imitation (Alg 1) on synthetic
ProMP data whose final "object" position is the goal, printing the epistemic entropy lower bound.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .._io import save_figure
from ..active import ImitationModality, ImitationObjective, Learner, task_modalities
from ..task import Task, box_grid

#: The synthetic task's goal box: the Panda throw's floor rectangle (m), so both demos look alike.
_SYNTHETIC_BOX = ((0.35, -0.3), (1.5, 0.3))

__all__ = ["run_demo", "SyntheticOracle", "synthetic_task"]


class SyntheticOracle:
    """Synthetic demonstrator: a smooth 10-D movement whose last 3 dims end at ``(goal, 0)``.

    The 7 "joints" are linear in the goal times a smooth-step profile; the "object" moves from
    ``(0.3, 0, 0.5)`` to ``(g_x, g_y, 0)`` along the same profile.
    """

    def __init__(self, n_steps: int = 100, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.gain = torch.as_tensor(rng.normal(size=(7, 2)))
        self.offset = torch.as_tensor(rng.normal(size=7))
        t = torch.linspace(0.0, 1.0, n_steps, dtype=torch.float64)
        self.profile = t**2 * (3 - 2 * t)

    def demonstrate(self, goal) -> torch.Tensor:
        goal = torch.as_tensor(goal, dtype=torch.float64)
        s = self.profile[:, None]
        joints = s * (self.gain @ goal + self.offset)
        start = torch.tensor([0.3, 0.0, 0.5], dtype=torch.float64)
        end = torch.cat([goal, goal.new_zeros(1)])
        return torch.cat([joints, start + s * (end - start)], -1)


def synthetic_task(oracle: SyntheticOracle) -> Task:
    """The synthetic demo as a :class:`~torchpromp.Task`: 7 "joints", an "object" whose final
    (x, y) is the goal."""
    box = torch.tensor(_SYNTHETIC_BOX, dtype=torch.float64)
    return Task(
        blocks={"robot": 7, "object": 3},
        robot="robot",
        goal=("object", (0, 1)),
        goal_bounds=box,
        n_steps=oracle.profile.numel(),
        demonstrate=oracle.demonstrate,
        name="synthetic",
    )


#: (record key, column header with unit, width, number format, scale) of the printed tables.
_SIM_COLUMNS = [
    ("iteration", "iteration", 9, "d", 1),
    ("modality", "modality", 9, "", 1),
    ("eer_imitation", "EER IL (nats)", 13, ".3f", 1),
    ("eer_intrinsic", "EER IM (nats)", 13, ".3f", 1),
    ("margin", "margin (nats)", 13, ".3f", 1),
    ("task_cost", "task cost (cm)", 14, ".2f", 100),
    ("elapsed", "time (s)", 8, ".0f", 1),
]
_SYNTHETIC_COLUMNS = [
    ("iteration", "iteration", 9, "d", 1),
    ("n_demos", "demos", 5, "d", 1),
    ("bound_at_goal", "bound at query (nats)", 21, ".3f", 1),
    ("mean_epistemic_bound", "mean bound (nats)", 17, ".3f", 1),
    ("elapsed", "time (s)", 8, ".0f", 1),
]


def _header(columns) -> str:
    return " | ".join(title.rjust(width) for _, title, width, _, _ in columns)


def _row(record: dict, columns) -> str:
    from .._progress import format_cell

    cells = []
    for key, _, width, spec, scale in columns:
        value = record.get(key)
        if key == "modality" and value is None:
            value = "initial"
        if isinstance(value, (int, float)) and not isinstance(value, bool) and scale != 1:
            value = float(value) * scale
        if spec == "d" and isinstance(value, float):
            spec = ".0f"
        cells.append(format_cell(value, width, spec) if spec else format_cell(value, width))
    return " | ".join(cells)


def _simulator(echo):
    """The simulator subpackage, or ``None`` (with the reason printed) when it cannot load."""
    from .._quiet import silenced_fds

    try:
        with silenced_fds(2):  # pybullet prints a build-time banner on import
            import pybullet  # noqa: F401
        from .. import sim
    except ImportError as exc:
        echo(
            f"The Panda simulator needs pybullet and pytorch-kinematics ({exc}); install them with "
            "`pip install 'torchpromp[sim]'`. Running the synthetic demo instead."
        )
        return None
    return sim


class _Session:
    """Progress of a demo session: a ticking bar, the current stage and a row per iteration."""

    def __init__(self, progress, columns, iterations: int) -> None:
        import time

        self.progress, self.columns, self.iterations = progress, columns, iterations
        self._clock, self._start = time.perf_counter, time.perf_counter()
        self._next = 0

    def fit(self, fit):
        def wrapped(data):
            self.progress.stage(
                f"iteration {self._next}: refitting the ProMP on {len(data)} trajectories"
            )
            return fit(data)

        return wrapped

    def evaluate(self, evaluate, what: str):
        def wrapped(model):
            self.progress.stage(f"iteration {self._next}: {what}")
            return evaluate(model)

        return wrapped

    def callback(self, record: dict) -> None:
        record["elapsed"] = self._clock() - self._start
        self.progress.row(_row(record, self.columns))
        self.progress.advance()
        self._next = record["iteration"] + 1
        self.progress.stage(
            f"iteration {self._next}: choosing the next query"
            if self._next <= self.iterations
            else "drawing demo.png"
        )

    def learn(self, task, initial, modalities, strategy, basis, seed, evaluate, what, **options):
        """The session's records: a :class:`~torchpromp.active.Learner` with the paper's model on
        ``basis``, ``evaluate`` reported as ``what``, one progress row per iteration."""
        from ..promp import PAPER_MODEL, BayesianProMP

        def fit(data):
            return BayesianProMP(basis, blocks=task.blocks, random_state=seed, **PAPER_MODEL).fit(
                data
            )

        options.setdefault("callback", self.callback)
        learner = Learner(
            task,
            initial,
            modalities,
            strategy,
            make_model=self.fit(fit),
            n_iterations=self.iterations,
            evaluate=self.evaluate(evaluate, what),
            seed=seed,
            **options,
        )
        return learner.run().records


def _run_sim(sim, out: Path, iterations: int, seed: int, echo, progress) -> Path:
    from ..basis import RBFBasis

    progress.stage("loading the demonstration database")
    db = sim.load_database("small")
    basis = RBFBasis(n_basis=30, n_steps=sim.N_STEPS)
    init = np.random.default_rng(seed).choice(len(db.goals), 2, replace=False)
    progress.stage("starting pybullet")
    task = sim.panda_throw_task(demonstrator=db, env=sim.PandaThrowEnv(), cost_grid=None)
    modalities = task_modalities(task)

    def evaluate(model) -> dict:
        return {"task_cost": float(sim.task_cost(model, grid=5).mean)}

    session = _Session(progress, _SIM_COLUMNS, iterations)
    progress.row(_header(_SIM_COLUMNS))
    records = session.learn(
        task,
        torch.as_tensor(np.asarray(db.trajectories)[init]),
        modalities,
        "active",
        basis,
        seed,
        evaluate,
        "task cost (25 rollouts)",
        goal_grid=task.grid(6),
    )
    return _plot(
        out,
        records,
        np.asarray(db.goals)[init],
        "task cost (cm)",
        "task_cost",
        100.0,
        "Task cost on the 5 × 5 goal grid",
    )


def _run_synthetic(out: Path, iterations: int, seed: int, echo, progress) -> Path:
    from ..basis import RBFBasis

    oracle = SyntheticOracle(seed=seed)
    basis = RBFBasis(n_basis=8, n_steps=100)
    gen = torch.Generator().manual_seed(seed)
    task = synthetic_task(oracle)
    bounds = task.goal_bounds
    init = bounds[0] + torch.rand(3, 2, generator=gen, dtype=torch.float64) * (
        bounds[1] - bounds[0]
    )
    trajs = torch.stack([oracle.demonstrate(g) for g in init])

    def evaluate(model) -> dict:
        objective = ImitationObjective(model, task)
        with torch.no_grad():
            return {"mean_epistemic_bound": float(objective(box_grid(objective.bounds, 8)).mean())}

    session = _Session(progress, _SYNTHETIC_COLUMNS, iterations)

    def callback(record: dict) -> None:
        record["bound_at_goal"] = record.get("value")
        session.callback(record)

    progress.row(_header(_SYNTHETIC_COLUMNS))
    records = session.learn(
        task,
        trajs,
        {"imitation": ImitationModality(task=task)},
        "imitation",
        basis,
        seed,
        evaluate,
        "epistemic bound on an 8 × 8 grid",
        callback=callback,
    )
    return _plot(
        out,
        records,
        init.numpy(),
        "mean epistemic lower bound (nats)",
        "mean_epistemic_bound",
        1.0,
        "Epistemic entropy lower bound over the goal space",
    )


def _plot(
    out: Path,
    records: list[dict],
    init_goals: np.ndarray,
    ylabel: str,
    key: str,
    scale: float,
    title: str,
) -> Path:
    import matplotlib.pyplot as plt

    fig = _figure(records, init_goals, ylabel, key, scale, title)
    path = Path(out) / "demo.png"
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _figure(
    records: list[dict], init_goals: np.ndarray, ylabel: str, key: str, scale: float, title: str
):
    """Left: the metric per iteration; right: the goal space (cm) and where new data ended."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    from .._plotting import CM as cm
    from .._plotting import integer_ticks, legend

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    points = [(r["iteration"], r[key] * scale) for r in records if r.get(key) is not None]
    ax1.plot(*zip(*points), marker="o", color="tab:blue", label=ylabel.split(" (")[0])
    ax1.set_title(title)
    ax1.set_xlabel("iteration")
    ax1.set_ylabel(ylabel)
    integer_ticks(ax1.xaxis)
    ax1.grid(alpha=0.3)
    legend(ax1)
    (x0, y0), (x1, y1) = _SYNTHETIC_BOX
    ax2.add_patch(
        Rectangle(
            (x0 * cm, y0 * cm), (x1 - x0) * cm, (y1 - y0) * cm, color="0.9", label="goal space"
        )
    )
    ax2.scatter(
        init_goals[:, 0] * cm,
        init_goals[:, 1] * cm,
        marker="*",
        s=120,
        color="0.3",
        label="initial demonstrations (goal)",
        zorder=3,
    )
    styles = {
        "imitation": ("o", "tab:orange", "demonstration (IL): final object position"),
        "intrinsic": ("^", "tab:green", "trial (IM): final object position"),
    }
    at: dict = {}  # iterations whose new data landed at the same spot share one annotation
    for r in records[1:]:
        marker, color, label = styles.get(r["modality"], styles["imitation"])
        x, y = r["outcome"][0] * cm, r["outcome"][1] * cm
        ax2.scatter(x, y, marker=marker, color=color, zorder=3, label=label)
        at.setdefault((round(x, 1), round(y, 1)), []).append(str(r["iteration"]))
    for (x, y), its in at.items():
        ax2.annotate(", ".join(its), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=8)
    ax2.set_title("New data per iteration (floor plane)")
    ax2.set_xlabel("x (cm)")
    ax2.set_ylabel("y (cm)")
    ax2.set_aspect("equal")
    ax2.set_xlim((x0 - 0.3) * cm, (x1 + 0.3) * cm)
    ax2.set_ylim((y0 - math.fabs(y1 - y0)) * cm, (y1 + math.fabs(y1 - y0)) * cm)
    annotation = Line2D([], [], ls="", marker="$n$", color="k", label="n = iteration of the query")
    legend(ax2, extra=[annotation], fontsize=7, loc="upper right")
    return fig


def run_demo(
    out: str | Path = "demo",
    iterations: int = 6,
    seed: int = 0,
    synthetic: bool = False,
    echo: Callable[[str], None] = print,
    progress: bool = True,
) -> Path:
    """Run the demo and return the path of ``out/demo.png``.

    Rows of the table (units in the headers; task cost in cm) are printed as each iteration ends,
    below a progress bar on stderr with the elapsed time, the ETA and the current stage.
    Without pybullet (and ``synthetic=False``) the reason is printed and the synthetic demo runs.
    """
    from .._progress import Progress

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with Progress(
        iterations + 1, desc="demo", unit="iteration", echo=echo, disable=not progress
    ) as bar:
        sim = None
        if not synthetic:
            bar.stage("loading the simulator (pybullet, pytorch-kinematics)")
            sim = _simulator(bar.row)
        if sim is None:
            bar.row(
                f"Synthetic ProMP data (no simulator): active imitation (Alg 1), {iterations} "
                "iterations from 3 demonstrations"
            )
            return _run_synthetic(out, iterations, seed, echo, bar)
        bar.row(
            f"Active choice of modality (Alg 3) on the Panda simulator: {iterations} iterations "
            "from 2 demonstrations; each iteration measures the task cost on 25 goals"
        )
        return _run_sim(sim, out, iterations, seed, echo, bar)
