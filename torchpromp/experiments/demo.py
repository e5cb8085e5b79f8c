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

from ..active import (DEFAULT_GOAL_SPACE, ImitationModality, ImitationObjective, IntrinsicModality,
                      box_grid, goal_bounds, goal_grid, run_session)

__all__ = ["run_demo", "SyntheticOracle"]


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


def _table(records: list[dict], columns: list[str], echo: Callable[[str], None]) -> None:
    echo(" | ".join(f"{c:>14}" for c in columns))
    for rec in records:
        cells = []
        for c in columns:
            v = rec.get(c)
            cells.append(f"{v:>14.4g}" if isinstance(v, float) else f"{str(v):>14}")
        echo(" | ".join(cells))


def _simulator():
    try:
        from .. import sim
        sim.load_database, sim.task_cost, sim.PandaThrowEnv  # noqa: B018 - the pieces the demo needs
    except (ImportError, AttributeError):
        return None
    return sim


def _run_sim(sim, out: Path, iterations: int, seed: int, echo) -> Path:
    from ..basis import RBFBasis
    from ..promp import BayesianProMP

    db = sim.load_database("small")
    basis = RBFBasis(n_basis=30, n_steps=sim.N_STEPS)
    init = np.random.default_rng(seed).choice(len(db.goals), 2, replace=False)
    env = sim.PandaThrowEnv()
    limits = np.stack([sim.constants.JOINT_LOWER, sim.constants.JOINT_UPPER])
    modalities = {"imitation": ImitationModality(sim.DatabaseOracle(db), goal_space=sim.GOAL_SPACE),
                  "intrinsic": IntrinsicModality(env, joint_limits=limits, velocity_limits=sim.constants.VELOCITY_LIMITS,
                                                 dt=sim.constants.DT)}

    def evaluate(model) -> dict:
        return {"task_cost": float(sim.task_cost(model, grid=5).mean)}

    echo(f"Active choice of modality (Alg 3) on the Panda simulator, {iterations} iterations from 2 demos")
    records = run_session(lambda d: BayesianProMP(basis, random_state=seed).fit(d),
                          torch.as_tensor(np.asarray(db.trajectories)[init]), modalities, "active", iterations,
                          evaluate=evaluate, seed=seed, goal_grid=goal_grid(sim.GOAL_SPACE, 6),
                          goal_space=sim.GOAL_SPACE)
    _table(records, ["iteration", "modality", "eer_imitation", "eer_intrinsic", "margin", "task_cost"], echo)
    return _plot(out, records, np.asarray(db.goals)[init], "task cost (m)", "task_cost")


def _run_synthetic(out: Path, iterations: int, seed: int, echo) -> Path:
    from ..basis import RBFBasis
    from ..promp import BayesianProMP

    oracle = SyntheticOracle(seed=seed)
    basis = RBFBasis(n_basis=8, n_steps=100)
    gen = torch.Generator().manual_seed(seed)
    bounds = goal_bounds()
    init = bounds[0] + torch.rand(3, 2, generator=gen, dtype=torch.float64) * (bounds[1] - bounds[0])
    trajs = torch.stack([oracle.demonstrate(g) for g in init])

    def evaluate(model) -> dict:
        objective = ImitationObjective(model)
        with torch.no_grad():
            return {"mean_epistemic_bound": float(objective(box_grid(objective.bounds, 8)).mean())}

    echo(f"Synthetic ProMP data (no simulator): active imitation (Alg 1), {iterations} iterations from 3 demos")
    records = run_session(lambda d: BayesianProMP(basis, random_state=seed).fit(d), trajs,
                          {"imitation": ImitationModality(oracle)}, "imitation", iterations,
                          evaluate=evaluate, seed=seed)
    for rec in records:
        rec["bound_at_goal"] = rec.get("value")
    _table(records, ["iteration", "n_demos", "bound_at_goal", "mean_epistemic_bound"], echo)
    return _plot(out, records, init.numpy(), "mean epistemic lower bound (nats)", "mean_epistemic_bound")


def _plot(out: Path, records: list[dict], init_goals: np.ndarray, ylabel: str, key: str) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot([r["iteration"] for r in records], [r[key] for r in records], marker="o")
    ax1.set_xlabel("iteration")
    ax1.set_ylabel(ylabel)
    ax1.grid(alpha=0.3)
    (x0, x1), (y0, y1) = DEFAULT_GOAL_SPACE
    ax2.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.9"))
    ax2.scatter(init_goals[:, 0], init_goals[:, 1], marker="*", s=80, color="0.4", label="initial demos")
    for r in records[1:]:
        marker = "o" if r["modality"] == "imitation" else "^"
        outcome = r["outcome"]
        ax2.scatter(outcome[0], outcome[1], marker=marker, color="tab:orange" if marker == "o" else "tab:green")
        ax2.annotate(str(r["iteration"]), (outcome[0], outcome[1]), fontsize=8)
    ax2.set_title("new data: final object position (o = IL, ^ = IM)")
    ax2.set_aspect("equal")
    ax2.set_xlim(x0 - 0.3, x1 + 0.3)
    ax2.set_ylim(y0 - math.fabs(y1 - y0), y1 + math.fabs(y1 - y0))
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path = Path(out) / "demo.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_demo(out: str | Path = "demo", iterations: int = 6, seed: int = 0, synthetic: bool = False,
             echo: Callable[[str], None] = print) -> Path:
    """Run the demo and return the path of ``out/demo.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = None if synthetic else _simulator()
    if sim is None:
        return _run_synthetic(out, iterations, seed, echo)
    return _run_sim(sim, out, iterations, seed, echo)
