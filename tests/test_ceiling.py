"""Space-filling designs, the greedy oracle of goals and the ceiling experiment."""

import numpy as np
import pytest
import torch
from scipy.spatial.distance import pdist
from scipy.stats import qmc

import torchpromp as tp
from torchpromp.active import (
    DesignModality,
    OracleModality,
    data_goals,
    energy_goals,
    maximin_goals,
    refit_with,
    sobol_goals,
)
from torchpromp.experiments.ceiling import arm_task, ceiling_table, detectable_effect, run_ceiling

BOX = torch.tensor([[-1.0, 0.5], [2.0, 1.5]], dtype=torch.float64)


def _unit(goals):
    return ((goals - BOX[0]) / (BOX[1] - BOX[0])).numpy()


def test_sobol_goals_are_scipys_scrambled_sequence_in_the_box():
    goals = sobol_goals(BOX, 6, seed=3)
    reference = qmc.Sobol(2, scramble=True, seed=3).random(8)[:6]
    np.testing.assert_allclose(_unit(goals), reference, rtol=0, atol=1e-12)
    assert torch.equal(goals, sobol_goals(BOX, 6, seed=3))
    assert not torch.equal(goals, sobol_goals(BOX, 6, seed=4))
    assert torch.equal(sobol_goals(BOX, 11, seed=3)[:6], goals)  # a prefix of the longer sequence


@pytest.mark.parametrize(
    "existing", [None, torch.tensor([[0.0, 1.0], [1.5, 0.6]], dtype=torch.float64)]
)
def test_maximin_goals_are_deterministic_and_inside_the_box(existing):
    goals = maximin_goals(BOX, 9, existing, n_candidates=256, seed=2)
    assert goals.shape == (9, 2)
    assert torch.equal(goals, maximin_goals(BOX, 9, existing, n_candidates=256, seed=2))
    assert ((goals >= BOX[0]) & (goals <= BOX[1])).all()
    assert len({tuple(g) for g in goals.tolist()}) == 9


@pytest.mark.parametrize("n", [4, 8, 16])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_maximin_spreads_goals_at_least_as_far_apart_as_sobol(n, seed):
    spread = pdist(_unit(maximin_goals(BOX, n, seed=seed))).min()
    assert spread >= pdist(_unit(sobol_goals(BOX, n, seed=seed))).min()


def test_maximin_keeps_away_from_existing_goals():
    existing = torch.tensor([[0.5, 1.0]], dtype=torch.float64)
    first = maximin_goals(BOX, 1, existing, n_candidates=512, seed=0)[0]
    candidates = sobol_goals(BOX, 512, seed=0)
    distance = np.linalg.norm(_unit(candidates) - _unit(existing), axis=-1)
    np.testing.assert_allclose(
        _unit(first[None]), _unit(candidates[[distance.argmax()]]), atol=1e-12
    )


def test_maximin_rejects_existing_goals_of_another_dimension():
    with pytest.raises(ValueError, match="existing"):
        maximin_goals(BOX, 2, torch.zeros(3, 3))


def _energy_distance(x, t):
    """Energy distance ``2 E|X - T| - E|X - X'| - E|T - T'|`` of point sets, written out in numpy."""
    d = lambda a, b: np.linalg.norm(a[:, None] - b[None], axis=-1).mean()  # noqa: E731
    return 2 * d(x, t) - d(x, x) - d(t, t)


@pytest.mark.parametrize(
    "existing", [None, torch.tensor([[-0.8, 0.6], [-0.5, 0.7], [-0.9, 0.9]], dtype=torch.float64)]
)
def test_energy_goals_take_the_greedy_minimum_of_the_energy_distance(existing):
    goals = energy_goals(BOX, 4, existing, n_candidates=128, seed=3)
    assert goals.shape == (4, 2) and ((goals >= BOX[0]) & (goals <= BOX[1])).all()
    assert torch.equal(goals, energy_goals(BOX, 4, existing, n_candidates=128, seed=3))
    target = _unit(sobol_goals(BOX, 128, seed=3))
    chosen = np.empty((0, 2)) if existing is None else _unit(existing)
    for goal in _unit(goals):  # each goal: the candidate of least energy distance, given the rest
        distance = [_energy_distance(np.vstack([chosen, c]), target) for c in target]
        np.testing.assert_allclose(goal, target[int(np.argmin(distance))], atol=1e-12)
        chosen = np.vstack([chosen, goal])


def test_energy_goals_fill_the_box_where_the_existing_goals_are_not():
    existing = torch.tensor([[-0.9, 0.6], [-0.7, 0.55], [-0.8, 0.8]], dtype=torch.float64)
    goals = _unit(energy_goals(BOX, 3, existing, n_candidates=512, seed=0))
    assert (goals.sum(-1) > 0.8).all()  # away from the corner the existing goals crowd
    many = energy_goals(BOX, 64, n_candidates=1024, seed=0)
    uniform = _unit(sobol_goals(BOX, 1024, seed=1))
    random = np.random.default_rng(0).uniform(size=(64, 2))
    assert _energy_distance(_unit(many), uniform) < 0.5 * _energy_distance(random, uniform)
    with pytest.raises(ValueError, match="existing"):
        energy_goals(BOX, 2, torch.zeros(0, 2))


def _toy_task(cost=None):
    """Robot and object both end on a non-linear function of the goal; cost: held-out error."""
    t = torch.linspace(0, 1, 15, dtype=torch.float64)[:, None]

    def demonstrate(goal):
        robot = t * torch.stack([goal[0] ** 2, torch.sin(2 * goal[1])])
        return torch.cat([robot, t * goal], -1)

    task = tp.Task(
        blocks={"robot": 2, "object": 2},
        robot="robot",
        goal=("object", (0, 1)),
        goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]),
        n_steps=15,
        demonstrate=demonstrate,
    )
    heldout = sobol_goals(task.goal_bounds, 16, seed=9)

    def held_out_cost(model):
        robot = model.goal_policy(heldout, task)[:, -1]
        truth = torch.stack([heldout[:, 0] ** 2, torch.sin(2 * heldout[:, 1])], -1)
        return {"task_cost": float((robot - truth).norm(dim=-1).mean())}

    return task.replace(cost=held_out_cost)


def _model(task, data):
    basis = tp.RBFBasis(n_basis=5, n_steps=task.n_steps)
    return tp.BayesianProMP(basis, blocks=dict(task.blocks), n_components=1, random_state=0).fit(
        data
    )


def test_oracle_chooses_the_arg_min_of_a_brute_force_loop():
    task = _toy_task()
    goals = torch.tensor([[-0.8, 0.3], [0.6, -0.5], [0.1, 0.9]], dtype=torch.float64)
    data = torch.stack([task.run_demonstrate(g) for g in goals])
    model = _model(task, data)
    oracle = OracleModality(task, "task_cost", candidates=7, seed=4)
    proposal = oracle.propose(model, torch.Generator().manual_seed(0))
    brute = [
        task.run_cost(_model(task, torch.cat([data, task.run_demonstrate(c)[None]])))["task_cost"]
        for c in oracle.candidates
    ]
    best = int(np.argmin(brute))
    assert torch.equal(proposal.query, oracle.candidates[best])
    np.testing.assert_allclose(oracle.last_costs.numpy(), brute, rtol=1e-9)
    np.testing.assert_allclose(proposal.value, min(brute), rtol=1e-9)
    assert torch.equal(oracle.execute(proposal), task.run_demonstrate(oracle.candidates[best]))


def test_oracle_takes_a_callable_cost_and_checks_its_arguments():
    task = _toy_task()
    data = torch.stack([task.run_demonstrate(g) for g in sobol_goals(task.goal_bounds, 3, seed=1)])
    model = _model(task, data)
    target = torch.tensor([0.5, 0.5], dtype=torch.float64)

    def near_target(m):  # lowest when the newest demonstration's goal is nearest the target
        return float((data_goals(m, task)[-1] - target).norm())

    oracle = OracleModality(task, near_target, candidates=sobol_goals(task.goal_bounds, 9, seed=2))
    chosen = oracle.propose(model, torch.Generator()).query
    assert int((oracle.candidates - target).norm(dim=-1).argmin()) == int(
        (oracle.candidates == chosen).all(-1).nonzero()
    )
    with pytest.raises(ValueError, match="candidates"):
        OracleModality(task, near_target, candidates=torch.zeros(4, 3))
    with pytest.raises(ValueError, match="no cost"):
        OracleModality(task.replace(cost=None), "task_cost")
    with pytest.raises(TypeError, match="cost"):
        OracleModality(task, 3.0)


def test_data_goals_are_the_demonstrated_goals():
    task = _toy_task()
    goals = sobol_goals(task.goal_bounds, 4, seed=5)
    model = _model(task, torch.stack([task.run_demonstrate(g) for g in goals]))
    np.testing.assert_allclose(data_goals(model, task).numpy(), goals.numpy(), atol=0.02)
    assert torch.allclose(refit_with(model, model.weights_[0]).weights_[-1], model.weights_[0])


@pytest.mark.parametrize("design", ["sobol", "maximin", "energy"])
def test_design_modality_in_a_session_is_seeded_and_asks_for_its_design(design):
    task = _toy_task()
    demos = torch.stack([task.run_demonstrate(g) for g in sobol_goals(task.goal_bounds, 3, seed=1)])

    def run(seed):
        modality = DesignModality(task, design, n_candidates=128)
        result = tp.active.learn(
            task,
            demos,
            "imitation",
            n_iterations=3,
            seed=seed,
            n_basis=5,
            modalities={"imitation": modality},
            model_options={"n_components": 1},
        )
        return torch.tensor(
            [r["query"] for r in result.records[1:]], dtype=torch.float64
        ), modality.seed

    queries, seed = run(0)
    assert torch.equal(queries, run(0)[0]) and not torch.equal(queries, run(1)[0])
    if design == "sobol":
        assert torch.allclose(queries, sobol_goals(task.goal_bounds, 3, seed))
    else:
        design_goals = maximin_goals if design == "maximin" else energy_goals
        assert torch.allclose(
            queries[0],
            design_goals(task.goal_bounds, 1, task.goal_of(demos), 128, seed)[0],
            atol=0.05,
        )
    with pytest.raises(ValueError, match="design"):
        DesignModality(task, "grid")


def test_arm_task_demonstrations_reach_their_goals():
    task = arm_task(n_steps=12)
    goals = task.grid(3)
    reached = torch.stack([task.goal_of(task.run_demonstrate(g)) for g in goals])
    torch.testing.assert_close(reached, goals, atol=1e-9, rtol=0)


def test_run_ceiling_pairs_the_initial_demonstrations(tmp_path):
    result = run_ceiling(
        arm_task(n_steps=12, n_heldout=8),
        ("random", "maximin", "oracle"),
        reps=2,
        n_iterations=2,
        n_basis=5,
        n_candidates=4,
        out=tmp_path,
    )
    start = {
        (r["rep"], r["strategy"]): r["task_cost"] for r in result["rows"] if r["iteration"] == 0
    }
    for rep in range(2):
        assert start[rep, "random"] == start[rep, "maximin"] == start[rep, "oracle"]
    assert result["csv"].exists() and result["json"].exists()
    assert set(result["differences"][2]) == {"random", "maximin", "oracle"}
    assert {r["iteration"] for r in result["rows"]} == {0, 1, 2}
    table = ceiling_table([result["csv"], result["csv"]], 2, pairs=[("oracle", "random")])
    d = result["differences"][2]["oracle"]
    assert f"{d['estimate']:+.4f} [{d['low']:+.4f}, {d['high']:+.4f}]" in table.splitlines()[2]


def test_ceiling_table_verdict_counts_the_samples_it_was_given(tmp_path):
    """One sample: "lower", not "lower in both samples"; two samples that disagree: "partly"."""
    from torchpromp.experiments.figures import write_csv

    def sample(name, gap):
        rng = np.random.default_rng(len(name))
        rows = [
            {"rep": rep, "strategy": s, "iteration": 3, "task_cost": c}
            for rep in range(10)
            for s, c in (
                ("random", 1.0 + 0.01 * rng.standard_normal()),
                ("maximin", 1.0 + 0.01 * rng.standard_normal()),
                ("oracle", 1.0 - gap),
            )
        ]
        path = tmp_path / f"{name}.csv"
        write_csv(path, rows)
        return path

    lower, same = sample("lower", 0.5), sample("same", 0.0)
    pairs = [("oracle", "random")]
    assert ceiling_table([lower], 3, pairs).splitlines()[2].endswith("| lower |")
    both = ceiling_table([lower, lower], 3, pairs).splitlines()[2]
    assert both.endswith("| lower in both samples |")
    assert (
        ceiling_table([lower, same], 3, pairs)
        .splitlines()[2]
        .endswith("| partly (1 of 2 samples) |")
    )


@pytest.mark.parametrize("n", [8, 20, 60])
def test_detectable_effect_has_the_stated_power(n):
    from scipy.stats import nct, t

    effect = detectable_effect(0.3, n)
    critical = t.ppf(0.975, n - 1)
    shift = effect / (0.3 / np.sqrt(n))  # exact power of the paired t-test: noncentral t
    power = nct.sf(critical, n - 1, shift) + nct.cdf(-critical, n - 1, shift)
    assert abs(power - 0.8) < 0.02


@pytest.mark.slow  # run_task's 30-RBF model: ~8 s
def test_the_designs_run_as_task_strategies(tmp_path):
    from torchpromp.experiments.task_runs import run_task

    out = run_task(
        "torchpromp.experiments.ceiling:arm_task",
        strategies=("il_energy", "il_maximin", "il_sobol"),
        reps=2,
        n_iterations=2,
        n_init=2,
        out=tmp_path,
        progress=False,
        task_options={"n_steps": 12, "n_heldout": 8},
    )
    assert out["final"]["task_cost"]["paired_difference"]["of"] == "il_energy - il_maximin"
    assert out["csv"].exists()


def test_run_ceiling_can_measure_only_the_reported_iterations():
    result = run_ceiling(
        arm_task(n_steps=12, n_heldout=8),
        ("random", "sobol"),
        reps=2,
        n_iterations=4,
        n_basis=5,
        evaluate_all=False,
    )
    assert {r["iteration"] for r in result["rows"]} == {0, 2, 4}
    assert set(result["differences"]) == {2, 4}


@pytest.mark.parametrize("paper_model", [False, True])
def test_run_ceiling_fits_the_library_defaults_unless_asked_for_the_papers_model(paper_model):
    from torchpromp.promp import PAPER_MODEL

    task = arm_task(n_steps=12, n_heldout=8)
    result = run_ceiling(
        task, ("random",), reps=2, n_iterations=1, n_basis=5, seed=3, paper_model=paper_model
    )
    assert result["settings"]["model"] == (
        "paper (PAPER_MODEL)" if paper_model else "library defaults"
    )
    box = task.goal_bounds.numpy()
    for rep in range(2):  # iteration 0: the model of the 3 initial random demonstrations
        goals = np.random.default_rng([3, rep]).uniform(box[0], box[1], size=(3, 2))
        demos = torch.stack([task.run_demonstrate(torch.from_numpy(g)) for g in goals])
        costs = {
            paper: task.run_cost(task.make_model(5, 3 + rep, **options).fit(demos))["task_cost"]
            for paper, options in ((False, {}), (True, PAPER_MODEL))
        }
        (row,) = [r for r in result["rows"] if r["rep"] == rep and r["iteration"] == 0]
        assert row["task_cost"] == pytest.approx(costs[paper_model], rel=1e-12)
        assert row["task_cost"] != pytest.approx(costs[not paper_model], rel=1e-3)


def test_panda_heldout_task_throws_at_held_out_sobol_goals_not_the_oracles():
    pytest.importorskip("pybullet")
    from torchpromp.experiments.ceiling import ceiling_modality, panda_heldout_task
    from torchpromp.sim.parallel import shared_env

    task = panda_heldout_task(n_heldout=3)
    heldout = sobol_goals(task.goal_bounds, 3, seed=7)
    candidates = ceiling_modality(task, "oracle", n_candidates=25).candidates
    assert torch.cdist(heldout, candidates).min() > 1e-3
    # a policy that throws the same way for every goal: the can lands at one point p, and the
    # cost is the mean distance from p to the held-out goals
    robot = task.run_demonstrate(task.goal_bounds.mean(0))[:, : task.blocks["robot"]]
    landed = shared_env().rollout(robot)[-1, 7:9]
    cost = task.run_cost(lambda goals: robot.expand(len(goals), -1, -1))["task_cost"]
    assert cost == pytest.approx(float((heldout - landed).norm(dim=-1).mean()), rel=1e-9)


def test_ceiling_table_joins_a_samples_runs_of_other_strategies(tmp_path):
    """A later run of one more strategy on the same repetitions pairs with the first run's rows."""
    from torchpromp.experiments.figures import write_csv

    base = {rep: 1.0 + 0.1 * rep for rep in range(6)}

    def run(name, strategy, cost, jitter=0.0):
        rows = [
            {"seed": 0, "rep": rep, "strategy": s, "iteration": 2, "task_cost": c}
            for rep in base
            for s, c in (("random", base[rep] * (1 + jitter)), (strategy, cost(rep)))
        ]
        write_csv(tmp_path / f"{name}.csv", rows)
        return str(tmp_path / f"{name}.csv")

    first = run("first", "maximin", lambda rep: base[rep] - 0.01)
    later = run("later", "energy", lambda rep: base[rep] - 0.03 - 0.001 * rep, jitter=1e-12)
    table = ceiling_table([f"{first},{later}"], 2, pairs=[("energy", "maximin")])
    # energy - maximin = -0.02 - 0.001 rep: mean -0.0225 over reps 0-5
    assert "| energy − maximin | -0.0225 [" in table and table.splitlines()[2].endswith("| lower |")
    clash = run("clash", "energy", lambda rep: base[rep], jitter=1e-3)
    with pytest.raises(ValueError, match="agree"):
        ceiling_table([f"{first},{clash}"], 2, pairs=[("energy", "random")])


def test_ceiling_figure_draws_one_panel_per_task(tmp_path):
    import matplotlib.image as mpimg

    from torchpromp.experiments.ceiling import ceiling_figure
    from torchpromp.experiments.figures import write_csv

    rng = np.random.default_rng(0)
    rows = [
        {"seed": 0, "rep": rep, "strategy": s, "iteration": 2, "task_cost": 1.0 + shift + noise}
        for rep in range(8)
        for s, shift in (("random", 0.0), ("sobol", -0.1), ("energy", -0.2))
        for noise in [0.01 * rng.standard_normal()]
    ]
    write_csv(tmp_path / "a.csv", rows)
    sample = str(tmp_path / "a.csv")
    path = ceiling_figure(
        {"task 1": ([sample, sample], 2), "task 2": ([sample], 2)},
        tmp_path / "ceiling.png",
        strategies=("sobol", "energy", "oracle"),  # no oracle rows: left out
    )
    image = mpimg.imread(path)
    assert image.shape[1] > image.shape[0] > 100
