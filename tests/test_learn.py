"""The task-first entry point: a user-defined point-mass task (no simulator) through Alg 1, 2 and 3.

The task is built from plain callables, as a user would: a commanded 2-D (or 3-D) position path
("robot") and the position of a mass that follows it with a first-order lag ("object"); the goal is
where the mass ends. The demonstrator draws a path whose mass lands exactly on the goal.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torchpromp as tp
from torchpromp import active

T, LAG = 30, 0.25
START = -1.5


def _lag(robot: torch.Tensor) -> torch.Tensor:
    """Mass position under ``x_{t+1} = x_t + LAG (r_{t+1} - x_t)``, starting at ``r_0``."""
    out = [robot[0]]
    for t in range(1, robot.shape[0]):
        out.append(out[-1] + LAG * (robot[t] - out[-1]))
    return torch.stack(out)


def _profiles():
    s = torch.linspace(0.0, 1.0, T, dtype=torch.float64)
    return s**2 * (3 - 2 * s), torch.sin(torch.pi * s)


def make_task(q: int = 2, fail_after: int | None = None, nan_after: int | None = None) -> tp.Task:
    calls = {"n": 0}
    ramp, bump = _profiles()
    gain_ramp = float(_lag(ramp[:, None])[-1, 0])  # the lag's final value for a unit ramp
    gain_bump = float(_lag(bump[:, None])[-1, 0])
    start = torch.full((q,), START, dtype=torch.float64)

    def demonstrate(goal: torch.Tensor) -> torch.Tensor:
        calls["n"] += 1
        if fail_after is not None and calls["n"] > fail_after:
            raise RuntimeError("the demonstrator went home")
        side = 1.0 if (calls["n"] % 2) else -1.0  # two styles: bend one way or the other
        bend = torch.zeros(q, dtype=torch.float64)
        bend[-1] = 0.4 * side
        amplitude = (goal - start - gain_bump * bend) / gain_ramp
        robot = start + ramp[:, None] * amplitude + bump[:, None] * bend
        out = torch.cat([robot, _lag(robot)], -1)
        if nan_after is not None and calls["n"] > nan_after:
            out[5, 0] = float("nan")
        return out

    def execute(robot: torch.Tensor) -> torch.Tensor:
        return torch.cat([robot, _lag(robot)], -1)

    bounds = torch.stack([-torch.ones(q), torch.ones(q)]).double()
    return tp.Task(
        blocks={"robot": q, "object": q},
        robot="robot",
        goal=("object", tuple(range(q))),
        goal_bounds=bounds,
        n_steps=T,
        dt=0.05,
        joint_limits=torch.stack([-3 * torch.ones(q), 3 * torch.ones(q)]),
        velocity_limits=torch.full((q,), 40.0),
        demonstrate=demonstrate,
        execute=execute,
        name="point_mass",
    )


def initial_demos(task: tp.Task, n: int = 4, seed: int = 0) -> torch.Tensor:
    goals = tp.task.goal_set(task.goal_bounds, n, "sobol", seed=seed)
    return torch.stack([task.demonstrate(g) for g in goals])


def test_the_demonstrator_reaches_the_goal():
    task = make_task()
    goal = torch.tensor([0.3, -0.6], dtype=torch.float64)
    traj = task.run_demonstrate(goal)
    assert torch.allclose(task.goal_of(traj), goal, atol=1e-12)
    assert torch.allclose(task.run_execute(task.robot_part(traj)), traj, atol=1e-12)


@pytest.mark.parametrize("strategy", ["imitation", "intrinsic", "active", "random"])
def test_learn_runs_each_algorithm_and_keeps_everything(strategy):
    task = make_task()
    demos = initial_demos(task)
    result = active.learn(task, demos, strategy=strategy, n_iterations=2, seed=0, n_basis=5)
    assert len(result.records) == 3 and result.error is None
    assert result.trajectories.shape == (demos.shape[0] + 2, T, 4)
    assert torch.equal(result.trajectories[:4], demos)
    for rec in result.records[1:]:
        assert rec["modality"] in ("imitation", "intrinsic") and isinstance(rec["query"], list)
        if strategy in ("imitation", "intrinsic"):
            assert rec["modality"] == strategy
        if rec["modality"] == "imitation":  # the demonstrator lands on the asked goal
            np.testing.assert_allclose(rec["outcome"], rec["query"], atol=1e-9)
    if strategy == "active":
        assert {"eer_imitation", "eer_intrinsic", "margin"} <= set(result.records[1])
    assert result.records[-1]["n_demos"] + result.records[-1]["n_trials"] == 6
    # the final model is fitted to every trajectory: its weights are the least-squares fit (numpy)
    phi = result.model.basis.matrix.numpy()
    ridge = result.model.basis.ridge
    w_ref = np.linalg.solve(
        phi.T @ phi + ridge * np.eye(phi.shape[1]), phi.T @ result.trajectories.numpy()
    )
    w_ref = np.transpose(w_ref, (0, 2, 1)).reshape(6, -1)  # dimension-major
    np.testing.assert_allclose(result.model.weights_.numpy(), w_ref, rtol=1e-6, atol=1e-7)


def test_same_seed_same_result_and_another_seed_differs():
    task = make_task()
    demos = initial_demos(task)
    a = active.learn(task, demos, strategy="random", n_iterations=3, seed=4, n_basis=5)
    b = active.learn(task, demos, strategy="random", n_iterations=3, seed=4, n_basis=5)
    c = active.learn(task, demos, strategy="random", n_iterations=3, seed=5, n_basis=5)
    assert [r.get("query") for r in a.records] == [r.get("query") for r in b.records]
    assert torch.equal(a.trajectories, b.trajectories)
    assert [r.get("query") for r in a.records] != [r.get("query") for r in c.records]


def test_alg1_query_is_the_objective_maximum_over_a_dense_grid():
    task = make_task()
    demos = initial_demos(task, 5)
    model = task.make_model(n_basis=5).fit(demos)
    objective = active.ImitationObjective(model, task)
    with torch.no_grad():
        brute = float(objective(task.grid(41)).max())
    learner = active.Learner(
        task,
        demos,
        active.task_modalities(task),
        "imitation",
        make_model=lambda d: task.make_model(n_basis=5).fit(d),
    )
    rec = learner.step()
    assert rec["value"] >= brute - 1e-6
    assert learner.iteration == 1 and learner.trajectories.shape[0] == 6


def test_three_dimensional_goal_uses_a_quasi_random_expectation_set():
    task = make_task(q=3)
    demos = initial_demos(task, 4)
    result = active.learn(task, demos, strategy="active", n_iterations=1, seed=0, n_basis=4)
    assert len(result.records[1]["query"]) in (2, 3) and result.trajectories.shape == (5, T, 6)
    assert active.default_ee_grid(task).shape == (100, 3)


def test_a_failing_demonstrator_stops_the_session_and_keeps_the_data():
    task = make_task(fail_after=5)  # 4 initial demos + 1 query, then it fails
    demos = initial_demos(task)
    with pytest.raises(RuntimeError, match="went home") as info:
        active.learn(task, demos, strategy="imitation", n_iterations=4, seed=0, n_basis=5)
    partial = info.value.partial_result
    assert partial.trajectories.shape == (5, T, 4) and len(partial.records) == 2
    assert partial.model.weights_.shape[0] == 5 and partial.error is info.value


def test_a_nan_from_the_demonstrator_is_a_value_error_naming_it():
    task = make_task(nan_after=4)
    demos = initial_demos(task)
    with pytest.raises(ValueError, match=r"Task.demonstrate\(goal\) contains 1 NaN") as info:
        active.learn(task, demos, strategy="imitation", n_iterations=2, seed=0, n_basis=5)
    assert info.value.partial_result.trajectories.shape == (4, T, 4)


def test_a_wrong_shaped_executor_is_a_value_error_naming_it():
    task = make_task().replace(execute=lambda robot: torch.zeros(T, 3))
    with pytest.raises(ValueError, match=r"Task.execute\(robot_trajectory\) must have shape"):
        active.learn(
            task, initial_demos(make_task()), strategy="intrinsic", n_iterations=1, n_basis=5
        )


def test_learn_checks_its_inputs():
    task = make_task()
    demos = initial_demos(task)
    with pytest.raises(ValueError, match="strategy"):
        active.learn(task, demos, strategy="greedy", n_iterations=1, n_basis=5)
    with pytest.raises(ValueError, match=r"trajectories must have shape \(N, n_steps, D\)"):
        active.learn(task, demos[:, :10], n_iterations=1, n_basis=5)
    with pytest.raises(ValueError, match="needs Task.execute"):
        active.learn(
            task.replace(execute=None), demos, strategy="intrinsic", n_iterations=1, n_basis=5
        )
    with pytest.raises(TypeError, match="torchpromp.Task"):
        active.learn({"blocks": 1}, demos)
    with pytest.raises(ValueError, match="N >= 2"):
        active.learn(task, demos[:1], strategy="imitation", n_iterations=1, n_basis=5)


def test_evaluate_at_measures_iteration_zero_and_the_named_iterations_only():
    task = make_task()
    demos = initial_demos(task)
    models = []

    def evaluate(model):
        models.append(model)
        return {"n_fitted": int(model.weights_.shape[0])}

    result = active.learn(
        task,
        demos,
        strategy="imitation",
        n_iterations=3,
        seed=0,
        n_basis=5,
        evaluate=evaluate,
        evaluate_at=(2, 3),
    )
    measured = [(r["iteration"], r.get("n_fitted")) for r in result.records]
    n0 = demos.shape[0]
    assert measured == [(0, n0), (1, None), (2, n0 + 2), (3, n0 + 3)]
    with pytest.raises(TypeError, match="evaluate_at"):
        active.learn(task, demos, strategy="imitation", n_iterations=1, n_basis=5, evaluate_at=2)
    with pytest.raises(ValueError, match="evaluate_at"):
        active.learn(task, demos, strategy="imitation", n_iterations=1, n_basis=5, evaluate_at=(0,))
