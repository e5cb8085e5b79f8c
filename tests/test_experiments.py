"""Tests of torchpromp.experiments: settings, resumable parallel runner, summaries, figure runs."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from torchpromp import experiments as ex
from torchpromp.experiments.figures import _equal_demo_rows, result_rows
from torchpromp.experiments.world import initial_indices


def _square(x: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {"x": x, "value": x * x + float(rng.normal())}


def _tasks(tmp_path, n=4):
    return [
        ex.Job(_square, {"x": i, "seed": i}, tmp_path / "runs" / f"rep_{i:03d}.json")
        for i in range(n)
    ]


def test_settings_paper_values_and_quick():
    s = ex.settings_for("fig4")
    assert (s.n_reps, s.n_init, s.n_iterations, s.task_grid, s.p_intrinsic) == (
        20,
        (2,),
        20,
        5,
        0.36,
    )
    assert s.strategies == ("il_active", "il_random", "il_min_likelihood")
    assert ex.settings_for("fig6").n_init == (5, 10)
    q = ex.settings_for("fig4", quick=True)
    assert (
        q.quick
        and q.database == "small"
        and q.n_reps < s.n_reps
        and q.n_iterations < s.n_iterations
    )
    assert ex.settings_for("fig4", n_reps=3, optimizer="tpe").n_reps == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"figure": "fig9"}, "figure"),
        ({"figure": "fig4", "optimizer": "adam"}, "optimizer"),
        ({"figure": "fig4", "n_reps": 0}, "reps"),
        ({"figure": "fig4", "strategies": ("il_greedy",)}, "strategies"),
        ({"figure": "fig6", "beta": -1.0}, "beta"),
        ({"figure": "fig6", "density": "sqrt"}, "density"),
        ({"figure": "fig4", "alpha": 1.0}, "alpha"),
        ({"figure": "fig8", "p_intrinsic": 1.5}, "p_intrinsic"),
    ],
)
def test_settings_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ex.settings_for(**kwargs)


def test_run_key_shared_between_fig7_and_fig8_but_not_quick():
    f7, f8 = ex.settings_for("fig7"), ex.settings_for("fig8")
    assert f7.run_key("choice", 2) == f8.run_key("choice", 2)
    assert f7.run_key("choice", 2) != ex.settings_for("fig7", quick=True).run_key("choice", 2)
    assert f8.run_key("choice", 2) != ex.settings_for("fig8", optimizer="tpe").run_key("choice", 2)


def test_runner_checkpoints_and_resumes(tmp_path):
    tasks = _tasks(tmp_path)
    with pytest.raises(ex.ExperimentInterrupted, match="resume"):
        ex.run_tasks(tasks, stop_after=1, progress=False)
    assert sorted(p.name for p in (tmp_path / "runs").glob("rep_*")) == ["rep_000.json"]
    stamp = tasks[0].path.stat().st_mtime_ns
    results = ex.run_tasks(tasks, progress=False)
    assert tasks[0].path.stat().st_mtime_ns == stamp  # a finished rep is never rerun
    fresh = ex.run_tasks(_tasks(tmp_path / "fresh"), progress=False)
    assert [r["value"] for r in results] == [r["value"] for r in fresh]
    assert [r["value"] for r in fresh] == [_square(i, i)["value"] for i in range(4)]
    assert not list((tmp_path / "runs").glob(".*tmp"))


def test_runner_parallel_equals_serial(tmp_path):
    serial = ex.run_tasks(_tasks(tmp_path / "a"), jobs=1, progress=False)
    parallel = ex.run_tasks(_tasks(tmp_path / "b"), jobs=2, progress=False)
    assert serial == parallel


def test_runner_bad_input(tmp_path):
    with pytest.raises(ValueError, match="backend"):
        ex.run_tasks(_tasks(tmp_path), backend="dask")
    with pytest.raises(ValueError, match="jobs"):
        ex.run_tasks(_tasks(tmp_path), jobs=0)


def test_summarise_mean_and_standard_error():
    rows = [{"strategy": "a", "n_init": 2, "iteration": 1, "task_cost": v} for v in (1.0, 2.0, 4.0)]
    (s,) = ex.summarise(rows)
    assert s["mean"] == pytest.approx(7 / 3)
    assert s["se"] == pytest.approx(np.std([1, 2, 4], ddof=1) / math.sqrt(3))
    assert s["n"] == 3


def test_equal_demo_baseline_takes_il_cost_at_same_number_of_demos():
    def rec(it, n_demos, cost, modality="imitation"):
        return {
            "iteration": it,
            "n_demos": n_demos,
            "n_trials": it - (n_demos - 2),
            "modality": modality,
            "task_cost": cost,
        }

    results = [
        {
            "strategy": "il_active",
            "n_init": 2,
            "rep": 0,
            "seed": 1,
            "records": [rec(i, 2 + i, 10.0 - i) for i in range(4)],
        },
        {
            "strategy": "choice",
            "n_init": 2,
            "rep": 0,
            "seed": 1,
            "records": [
                rec(0, 2, 10.0),
                rec(1, 3, 9.0),
                rec(2, 3, 8.5, "intrinsic"),
                rec(3, 4, 7.0),
            ],
        },
    ]
    derived = _equal_demo_rows(result_rows(results))
    assert [(r["iteration"], r["task_cost"]) for r in derived] == [
        (0, 10.0),
        (1, 9.0),
        (2, 9.0),
        (3, 8.0),
    ]
    assert not any(r["interpolated"] for r in derived)


def test_equal_demo_baseline_interpolates_between_measured_demo_counts():
    # eval_every = 2: IL-only measured at 2, 4, 6 demos; the choice at iterations 0, 2, 4 with 2, 3, 6 demos
    def rec(it, n_demos, cost):
        return {
            "iteration": it,
            "n_demos": n_demos,
            "n_trials": it - (n_demos - 2),
            "modality": "imitation",
            "task_cost": cost,
            "task_cost_interior": None if cost is None else cost / 2,
        }

    il = [rec(i, 2 + i, 10.0 - i if i % 2 == 0 else None) for i in range(5)]
    results = [
        {"strategy": "il_active", "n_init": 2, "rep": 0, "seed": 1, "records": il},
        {
            "strategy": "choice",
            "n_init": 2,
            "rep": 0,
            "seed": 1,
            "records": [
                rec(0, 2, 10.0),
                rec(1, 3, None),
                rec(2, 3, 8.5),
                rec(3, 4, None),
                rec(4, 6, 7.0),
            ],
        },
    ]
    derived = _equal_demo_rows(result_rows(results))
    # 3 demos lies half-way between IL's 2 (cost 10) and 4 (cost 8); 6 demos is beyond IL's last count
    assert [(r["iteration"], r["task_cost"], r["interpolated"]) for r in derived] == [
        (0, 10.0, False),
        (2, 9.0, True),
        (4, 6.0, False),
    ]
    assert derived[1]["task_cost_interior"] == pytest.approx(4.5)


def test_initial_indices_paired_and_distinct():
    a = initial_indices(50, 5, seed=0, rep=3)
    assert len(set(a.tolist())) == 5 and (a < 50).all()
    assert np.array_equal(a, initial_indices(50, 5, seed=0, rep=3))
    assert not np.array_equal(a, initial_indices(50, 5, seed=0, rep=4))
    assert np.array_equal(initial_indices(50, 12, seed=0, rep=3)[:5], a)  # nested: Fig 5's 10 ⊂ 30
    with pytest.raises(ValueError, match="database"):
        initial_indices(3, 5, 0, 0)


def test_reproduce_unknown_figure(tmp_path):
    with pytest.raises(ValueError, match="figure"):
        ex.reproduce("fig0", out=tmp_path)


def _tiny(figure, out, **kw):
    pytest.importorskip("pybullet")
    pytest.importorskip("torchpromp.promp")
    return ex.reproduce(figure, out=out, quick=True, progress=False, **kw)


def test_quick_run_end_to_end_and_resume_after_interruption(tmp_path):
    kw = dict(reps=2, n_iterations=1, task_grid=2, strategies=("il_random",))
    with pytest.raises(ex.ExperimentInterrupted):
        _tiny("fig4", tmp_path / "a", stop_after=1, **kw)
    assert len(list((tmp_path / "a" / "runs").rglob("rep_*.json"))) == 1
    assert not (tmp_path / "a" / "fig4.csv").exists()
    resumed = _tiny("fig4", tmp_path / "a", **kw)
    fresh = _tiny("fig4", tmp_path / "b", **kw)
    assert (tmp_path / "a" / "fig4.csv").read_text() == (tmp_path / "b" / "fig4.csv").read_text()
    assert resumed["summary"] == fresh["summary"]
    payload = json.loads((tmp_path / "a" / "fig4.json").read_text())
    assert len(payload["code_versions"]) == 1
    settings = payload["settings"]
    assert settings["n_reps"] == 2 and settings["database"] == "small" and settings["quick"] is True
    assert (tmp_path / "a" / "fig4.png").stat().st_size > 1000
    rows = list(__import__("csv").DictReader((tmp_path / "a" / "fig4.csv").open()))
    assert len(rows) == 2 * 2 and all(0 < float(r["task_cost"]) < 3 for r in rows)
    assert {r["n_demos"] for r in rows if r["iteration"] == "1"} == {"3"}


@pytest.mark.slow
@pytest.mark.parametrize("figure", ["fig3", "fig5", "fig6", "fig7", "fig8"])
def test_quick_figures_run(tmp_path, figure):
    result = _tiny(figure, tmp_path, jobs=2)
    assert (tmp_path / f"{figure}.png").stat().st_size > 1000
    if figure == "fig7":
        assert 0.0 <= result["p_intrinsic_overall"] <= 1.0
    if figure == "fig8":
        assert {s["strategy"] for s in result["summary"]} >= {
            "choice",
            "il_equal_demos",
            "random_choice",
        }


def test_ray_backend_missing_dependency_is_a_clear_error(tmp_path):
    try:
        import ray  # noqa: F401

        pytest.skip("ray is installed")
    except ImportError:
        pass
    with pytest.raises(ValueError, match="ray"):
        ex.run_tasks(_tasks(tmp_path), backend="ray", progress=False)


def test_serial_runner_restores_torch_threads(tmp_path):
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ex.run_tasks(_tasks(tmp_path, 1), progress=False)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_repetition_records_joint_limit_warnings_instead_of_printing(monkeypatch):
    pytest.importorskip("pybullet")
    import warnings
    from torchpromp.experiments import world
    from torchpromp.sim import JointLimitWarning

    def fake(settings, strategy, n_init, rep):
        for _ in range(3):
            warnings.warn("clipped", JointLimitWarning)
        warnings.warn("other", UserWarning)
        return {"records": []}

    monkeypatch.setattr(world, "_run_repetition", fake)
    with pytest.warns(UserWarning, match="other") as caught:
        result = world.run_repetition({}, "il_random", 2, 0)
    assert result["joint_limit_warnings"] == 3
    assert not [w for w in caught if issubclass(w.category, JointLimitWarning)]


def test_claims_are_ratios_per_metric():
    from torchpromp.experiments.figures import _claims

    summary = [
        {"strategy": s, "n_init": 2, "iteration": 5, "metric": m, "mean": v}
        for s, m, v in [
            ("il_active", "task_cost", 1.0),
            ("il_random", "task_cost", 4.0),
            ("il_active", "task_cost_interior", 3.0),
            ("il_random", "task_cost_interior", 2.0),
        ]
    ]
    claims = _claims(ex.settings_for("fig4"), summary)
    assert claims["il_active/il_random n_init=2 iteration=5"] == 0.25
    assert claims["il_active/il_random n_init=2 iteration=5 (interior grid)"] == 1.5


@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_checkpoint_of_another_code_version_is_set_aside_not_mixed(tmp_path):
    from torchpromp.experiments import world
    from torchpromp.experiments.checkpoints import (
        CheckpointWarning,
        task_identity,
        write_checkpoint,
    )

    kw = dict(reps=2, n_iterations=0, task_grid=2, strategies=("il_random",))
    _tiny("fig4", tmp_path, **kw)
    first = next((tmp_path / "runs").rglob("rep_000.json"))
    task = ex.Job(world.run_repetition, json.loads(first.read_text())["task"]["kwargs"], first)
    stored = json.loads(first.read_text())["result"]
    write_checkpoint(
        first,
        task_identity(task.fn, task.kwargs),
        {**stored, "code_version": "0.0.0+old"},
        "0.0.0+old",
    )
    with pytest.warns(CheckpointWarning, match="code version 0.0.0") as caught:
        result = _tiny("fig4", tmp_path, **kw)
    assert first.name in str(caught[0].message)
    assert result["code_versions"] == [world.code_version()]
    assert len(list(first.parent.glob("rep_000.json.stale-*"))) == 1


def test_optimizer_list_is_the_registry():
    from torchpromp import optim

    assert ex.OPTIMIZERS == optim.available_methods()


def test_the_runner_has_no_task_alias():
    from torchpromp.experiments import runner

    for module in (runner, ex):
        with pytest.raises(AttributeError):
            module.Task  # noqa: B018 - torchpromp.Task describes a learning task; the runner's unit is Job


@pytest.mark.sim
@pytest.mark.parametrize(
    "strategy", ["il_lookahead", "il_gp_variance", "il_gp_nipv", "im_lookahead", "choice_lookahead"]
)
def test_beyond_paper_strategies_run_a_quick_repetition(strategy):
    """The look-ahead and GP strategies run through the experiment runner (one quick iteration)."""
    pytest.importorskip("pybullet")
    from torchpromp.experiments.world import run_repetition

    s = ex.settings_for("fig4", quick=True, n_iterations=1, strategies=(strategy,), task_grid=2)
    result = run_repetition(s.to_dict(), strategy, 2, 0)
    first, last = result["records"]
    assert math.isfinite(first["task_cost"]) and math.isfinite(last["task_cost"])
    if strategy == "im_lookahead":
        assert last["modality"] == "intrinsic" and last["n_trials"] == 1
        return
    if strategy == "choice_lookahead":
        assert last["modality"] in ("imitation", "intrinsic") and "margin" in last
        return
    assert last["modality"] == "imitation" and last["n_demos"] == 3
    lo, hi = (0.35, -0.3), (1.5, 0.3)  # the Panda task's goal box (m)
    assert all(a <= g <= b for g, a, b in zip(last["query"], lo, hi))


@pytest.mark.sim
@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_raising_reps_and_changing_the_strategy_list_reuse_every_checkpoint(tmp_path):
    """A checkpoint is keyed on what the repetition depends on, not on n_reps or the figure's list."""
    first = ex.reproduce(
        "fig4", out=tmp_path, quick=True, reps=1, strategies=("il_random",), progress=False
    )
    (ckpt,) = (tmp_path / "runs").glob("il_random-*/rep_000.json")
    before = ckpt.stat().st_mtime_ns
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a set-aside checkpoint would warn
        second = ex.reproduce(
            "fig4",
            out=tmp_path,
            quick=True,
            reps=2,
            strategies=("il_random", "il_active"),
            progress=False,
        )
    assert ckpt.stat().st_mtime_ns == before
    set_aside = [p for p in (tmp_path / "runs").rglob("rep_*.json.*")]
    assert not set_aside  # nothing set aside (they are renamed rep_NNN.json.<reason>-<ns>)
    rep0 = [
        s for s in second["summary"] if s["strategy"] == "il_random" and s["metric"] == "task_cost"
    ]
    assert {s["n"] for s in rep0} == {2}
    assert first["summary"][0]["n"] == 1


def test_fig3_curves_are_kept_apart_from_fig4s():
    """Fig 3 records goal marginals, so its il_active repetitions are not Fig 4's."""
    fig3, fig4 = (
        ex.settings_for("fig3"),
        ex.settings_for("fig4", n_reps=1, strategies=("il_active",)),
    )
    assert fig3.run_key("il_active", 2) != fig4.run_key("il_active", 2)
    assert fig3.repetition_settings("il_active")["record_marginal"] is True
    assert ex.settings_for("fig7").run_key("choice", 2) == ex.settings_for("fig8").run_key(
        "choice", 2
    )
