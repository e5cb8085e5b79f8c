"""``torchpromp teach``: a scripted person, a kill between steps, consent before any robot movement,
limit checks (the policy of ``learn``), task-file errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from torchpromp.cli import app
from torchpromp.demos import load_csv
from torchpromp.limits import check_motion
from torchpromp.teach import goal_space_figure, load_teaching_task, teach_step

runner = CliRunner()

TASK = """
name = "reach and place"
duration = 2.0
n_steps = 40
n_basis = 6
robot = "arm"

[blocks]
arm = 2
cup = 2

[goal]
block = "cup"
dims = [0, 1]
low = [0.0, 0.0]
high = [1.0, 1.0]
units = "m"
"""


def person(folder: Path, goal, index: int) -> Path:
    """The demonstrator: reaches towards the goal, recorded at its own length and uneven times."""
    rng = np.random.default_rng(100 + index)
    n = int(rng.integers(35, 70))
    stamps = np.cumsum(rng.uniform(0.02, 0.05, n))
    s = (stamps - stamps[0]) / (stamps[-1] - stamps[0])
    ease = 3 * s**2 - 2 * s**3
    g = np.asarray(goal, dtype=float)
    arm = np.stack([0.8 * g[0] * ease, 0.8 * g[1] * ease + 0.1 * np.sin(np.pi * s)], -1)
    cup = g[None, :] * ease[:, None] + 0.002 * rng.normal(size=(n, 2))
    path = folder / f"person_{index:03d}.csv"
    tmp = (
        folder / f".{path.name}.part"
    )  # written elsewhere, then moved in: the driver never reads half a file
    lines = ["time,arm.0,arm.1,cup.0,cup.1"] + [
        ",".join(repr(float(v)) for v in (t, *a, *c)) for t, a, c in zip(stamps, arm, cup)
    ]
    tmp.write_text("\n".join(lines) + "\n")
    tmp.rename(path)
    return path


def proposal(folder: Path) -> dict:
    return json.loads((folder / "teach" / "proposal.json").read_text())


@pytest.fixture()
def session(tmp_path):
    (tmp_path / "task.toml").write_text(TASK)
    person(tmp_path, [0.2, 0.3], 0)
    person(tmp_path, [0.8, 0.6], 1)
    return tmp_path


@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_five_scripted_steps_survive_a_kill_between_steps(session):
    goals = []
    for k in range(5):
        n_before = len(list(session.glob("*.csv")))
        if k == 2:
            # run without --once: it proposes, then waits for the person; kill it while it waits
            env = dict(
                os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]), OMP_NUM_THREADS="1"
            )
            proc = subprocess.Popen(
                [sys.executable, "-m", "torchpromp.cli", "teach", str(session)],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
            )
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                path = session / "teach" / "proposal.json"
                if path.exists() and proposal(session)["step"] == n_before and proc.poll() is None:
                    break
                assert proc.poll() is None, proc.stdout.read().decode()
                time.sleep(0.5)
            proc.send_signal(signal.SIGKILL)
            proc.wait(30)
        else:
            result = runner.invoke(app, ["teach", str(session), "--once"])
            assert result.exit_code == 0, result.output
            assert "please demonstrate goal" in result.output
        rec = proposal(session)
        assert rec["step"] == n_before and rec["modality"] == "imitation" and rec["rule"] == "Alg 1"
        assert rec["n_components"] >= 1
        goal = np.asarray(rec["goal"])
        assert ((goal >= -1e-9) & (goal <= 1 + 1e-9)).all()  # inside the goal box
        assert Path(rec["picture"]).exists()
        goals.append(goal)
        person(session, goal, 10 + k)
    assert len(list(session.glob("*.csv"))) == 7
    log = [json.loads(line) for line in (session / "teach" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2, 3, 5, 6]  # the killed step 4 was never logged ...
    assert not np.allclose(goals[0], goals[1])
    # ... and a restart continues from the files: the same files give the same proposal
    first = runner.invoke(app, ["teach", str(session), "--once"])
    again = runner.invoke(app, ["teach", str(session), "--once"])
    assert first.exit_code == again.exit_code == 0
    assert proposal(session)["step"] == 7
    assert first.output.split("picture")[0] == again.output.split("picture")[0]


def test_picture_is_readable(session):
    from torchpromp.promp import BayesianProMP  # noqa: F401  (the model comes from a step)

    record = teach_step(session, once=True, echo=lambda s: None)
    tt = load_teaching_task(session)
    from torchpromp.teach import _make_model, _recorded

    _, recorded, data = _recorded(session, tt)
    fig = goal_space_figure(
        tt,
        tt.task.goal_of(data).numpy(),
        np.asarray(record["goal"]),
        _make_model(tt, recorded)(data),
        "title",
    )
    ax = fig.axes[0]
    assert ax.get_title() == "title"
    assert ax.get_xlabel() == "cup.0 (m)" and ax.get_ylabel() == "cup.1 (m)"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert (
        "proposed next goal" in labels
        and "goal box" in labels
        and "model's goal marginal" in labels
    )
    assert any("demonstrations" in label for label in labels)


def test_the_model_fits_the_demonstrations_as_recorded(session):
    """The learner's model is the fit of the CSV files with their own time stamps and lengths
    (an independent fit through ``torchpromp.demos``), not of copies resampled to the step grid."""
    import torch

    from torchpromp import BayesianProMP, RBFBasis
    from torchpromp.demos import load_csv_folder
    from torchpromp.teach import _make_model, _recorded, resample

    person(session, [0.5, 0.9], 2)
    tt = load_teaching_task(session)
    _, recorded, data = _recorded(session, tt)
    model = _make_model(tt, recorded)(data)
    demos = load_csv_folder(session, blocks={"arm": 2, "cup": 2})

    def fit(trajectories, times=None):
        return BayesianProMP(
            RBFBasis(n_basis=6, n_steps=40),
            blocks={"arm": 2, "cup": 2},
            n_components="bic",
            random_state=0,
        ).fit(trajectories, times=times)

    as_recorded = fit(demos.trajectories, demos.times)
    torch.testing.assert_close(model.weights_, as_recorded.weights_, rtol=0, atol=1e-12)
    resampled = fit(
        torch.tensor(
            np.stack([resample(t, x, 40) for t, x in zip(demos.times, demos.trajectories)])
        )
    )
    assert (model.weights_ - resampled.weights_).abs().max() > 1e-6  # the two fits do differ


def test_a_fresh_folder_asks_for_seeded_demonstrations_first(tmp_path):
    (tmp_path / "task.toml").write_text(TASK)
    rec = teach_step(tmp_path, once=True, echo=lambda s: None)
    assert rec["step"] == 0 and rec["rule"].startswith("uniform")
    assert rec == teach_step(tmp_path, once=True, echo=lambda s: None)


def test_motion_checks_refuse_or_time_scale_never_clip():
    t = np.linspace(0, 1, 51)
    q = np.stack(
        [np.sin(2 * np.pi * t), 0.5 * t], -1
    )  # peak speed 2π/s·(1/dt) at dt = 0.02 s -> 6.28 rad/s
    ok = check_motion(q, 0.02, np.array([[-2.0, -1.0], [2.0, 1.0]]), np.array([10.0, 10.0]))
    assert ok.ok and ok.time_scale == 1.0 and np.array_equal(ok.trajectory.numpy(), q)
    slow = check_motion(q, 0.02, None, np.array([3.0, 10.0]))
    assert slow.ok and slow.time_scale > 2.0 and "time-scaled" in slow.message
    speed = np.abs(np.diff(slow.trajectory.numpy(), axis=0)) / 0.02
    assert (speed <= np.array([3.0, 10.0])).all()
    assert np.allclose(slow.trajectory[[0, -1]], q[[0, -1]])  # the same path, slower
    # the path itself: every re-timed sample lies on the piecewise-linear path of the input
    # (numpy's interp at the sample's phase, an independent reference)
    phase = np.linspace(0, 1, slow.trajectory.shape[0])
    path = np.stack([np.interp(phase, t, q[:, j]) for j in range(2)], -1)
    np.testing.assert_allclose(slow.trajectory.numpy(), path, atol=1e-12)
    refused = check_motion(q, 0.02, np.array([[-0.5, -1.0], [0.5, 1.0]]), None)
    assert not refused.ok and "refused: joint 0" in refused.message and refused.record()["refused"]
    clipped = check_motion(q, 0.02, np.array([[-0.5, -1.0], [0.5, 1.0]]), None, policy="clip")
    assert clipped.ok and clipped.clipped == int((np.abs(q[:, 0]) > 0.5).sum())
    np.testing.assert_array_equal(clipped.trajectory.numpy(), np.clip(q, [-0.5, -1.0], [0.5, 1.0]))


def test_task_file_errors_name_the_file_and_key(tmp_path):
    with pytest.raises(ValueError, match="no task file"):
        load_teaching_task(tmp_path)
    (tmp_path / "task.toml").write_text(TASK.replace('robot = "arm"', ""))
    with pytest.raises(ValueError, match=r"task.toml: missing key 'robot'"):
        load_teaching_task(tmp_path)
    (tmp_path / "task.toml").write_text(TASK.replace("low = [0.0, 0.0]", "low = [0.0]"))
    with pytest.raises(ValueError, match=r"task.toml"):
        load_teaching_task(tmp_path)
    (tmp_path / "task.toml").unlink()
    (tmp_path / "task.json").write_text('{"blocks": {"arm": 2},\n "robot": }')
    with pytest.raises(ValueError, match=r"task.json, line 2"):
        load_teaching_task(tmp_path)
    result = runner.invoke(app, ["teach", str(tmp_path), "--once"])
    assert result.exit_code == 2 and "task.json, line 2" in result.output


def toy_execute(robot_trajectory, dt):
    """A stand-in robot: the cup follows the arm, 1.25 times as far."""
    q = np.asarray(robot_trajectory)
    return np.concatenate([q, 1.25 * q], -1)


def test_with_an_executor_robot_trials_are_checked_shown_and_saved(session):
    from torchpromp import active

    if not hasattr(active, "Learner"):
        pytest.skip("torchpromp.active.Learner (Alg 3) is not available")
    base = TASK.replace('robot = "arm"', 'robot = "arm"\nexecutor = "test_teach:toy_execute"')
    limits = "\n[limits]\nvelocity = [0.4, 0.4]\n"
    (session / "task.toml").write_text(base + limits)
    rec = teach_step(session, once=True, echo=lambda s: None)  # Alg 3 chooses a modality
    assert rec["rule"] == "Alg 3" and rec["modality"] in ("imitation", "intrinsic")
    # robot trials only: the movement is checked, shown, and (not in a dry run) executed
    (session / "task.toml").write_text(
        base.replace('name = "reach and place"', 'name = "reach and place"\nstrategy = "intrinsic"')
        + limits
    )
    dry = teach_step(session, dry_run=True, echo=lambda s: None)  # shows, executes nothing
    assert dry["modality"] == "intrinsic" and dry["rule"] == "Alg 2"
    assert Path(dry["motion_picture"]).exists() and "new_file" not in dry
    assert not list(session.glob("trial_*.csv")) and dry["executed"] is False
    done = teach_step(session, execute=True, echo=lambda s: None)  # consent given: it runs
    assert done["executed"] is True
    trial = session / done["new_file"]
    assert trial.name.startswith("trial_") and trial.exists()
    if done["time_scale"] > 1:  # slowed down, never clipped
        assert "time-scaled" in done["motion"]
    t, states, _ = load_csv(trial)
    speed = np.abs(np.diff(states[:, :2], axis=0)) / np.diff(t)[:, None]
    assert (speed <= 0.4 + 1e-9).all()  # every speed within its limit
    refused = base.replace('robot = "arm"', 'robot = "arm"\nstrategy = "intrinsic"')
    (session / "task.toml").write_text(
        refused + "\n[limits]\nposition_low = [-1e-3, -1e-3]\nposition_high = [1e-3, 1e-3]\n"
    )
    stop = teach_step(session, execute=True, echo=lambda s: None)
    assert stop["refused"] and stop["stop"] and "refused" in stop["motion"]
    assert len(list(session.glob("trial_*.csv"))) == 1  # nothing was executed


CALLS: list[np.ndarray] = []


def recording_execute(robot_trajectory, dt):
    """A robot that records every movement it is asked to make (and moves as ``toy_execute``)."""
    CALLS.append(np.array(robot_trajectory))
    return toy_execute(robot_trajectory, dt)


def _robot_session(folder: Path, limits: str = "") -> None:
    base = TASK.replace(
        'robot = "arm"',
        'robot = "arm"\nexecutor = "test_teach:recording_execute"\nstrategy = "intrinsic"',
    )
    (folder / "task.toml").write_text(base + limits)


def test_nothing_moves_without_consent(session):
    """``--once`` and ``--dry-run`` never call the executor; a plain run asks and executes only on
    a yes; ``--execute`` is consent; ``--execute --once`` is refused."""
    _robot_session(session)
    CALLS.clear()
    for flags in (["--once"], ["--dry-run"]):
        result = runner.invoke(app, ["teach", str(session), *flags])
        assert result.exit_code == 0, result.output
        assert "robot trial" in result.output and "not executed" in result.output
        assert CALLS == [] and not list(session.glob("trial_*.csv"))
        assert proposal(session)["executed"] is False
    no = runner.invoke(app, ["teach", str(session)], input="n\n")  # asked, declined
    assert no.exit_code == 0 and "execute this movement on the robot?" in no.output
    assert "no consent" in no.output and CALLS == [] and not list(session.glob("trial_*.csv"))
    silent = runner.invoke(app, ["teach", str(session)], input="")  # no answer is no consent
    assert silent.exit_code == 0 and CALLS == []
    yes = runner.invoke(app, ["teach", str(session)], input="y\n")  # one yes: one movement
    assert yes.exit_code == 0, yes.output
    assert len(CALLS) == 1 and len(list(session.glob("trial_*.csv"))) == 1
    both = runner.invoke(app, ["teach", str(session), "--execute", "--once"])
    assert both.exit_code == 2 and "--execute" in both.output and len(CALLS) == 1
    assert teach_step(session, execute=True, echo=lambda s: None)["executed"] is True
    assert len(CALLS) == 2


def test_learn_and_teach_apply_one_limits_policy(tmp_path):
    """The same three movements through learn's robot-trial modality and through a teach step:
    refused (a position outside the limits) or re-timed (too fast) alike, the executor getting the
    same samples; clipping only with ``limits.policy = "clip"``, and reported by both."""
    from torchpromp import active
    from torchpromp.limits import MotionRefused
    from torchpromp.teach import _Step

    limits = (
        "\n[limits]\nposition_low = [-1.0, -1.0]\nposition_high = [1.0, 1.0]\n"
        "velocity = [0.5, 0.5]\n"
    )
    s = torch.linspace(0, 1, 40, dtype=torch.float64)[:, None]
    slow = torch.cat([0.3 * s, 0.2 * s], -1)  # 0.3 rad in 2 s: within every limit
    fast = torch.cat([(1.8 * s).clamp(max=0.9), -0.2 * s], -1)  # 0.9 rad/s > 0.5: re-timed
    outside = torch.cat([1.5 * s, 0.1 * s], -1)  # joint 0 reaches 1.5 > 1
    for policy in ("refuse", "clip"):
        folder = tmp_path / policy
        folder.mkdir()
        _robot_session(folder, limits + (f'policy = "{policy}"\n' if policy == "clip" else ""))
        (folder / "teach").mkdir()
        tt = load_teaching_task(folder)
        assert tt.task.limit_policy == policy
        task = tt.task.replace(
            execute=lambda r: torch.as_tensor(recording_execute(r.numpy(), tt.task.dt))
        )
        modality = active.IntrinsicModality(task=task)
        for move in (slow, fast, outside):
            CALLS.clear()
            step = _Step(
                folder, tt, None, [], [], False, False, True, None, 0.1, None, lambda m: None
            )
            learn_proposal = active.Proposal("intrinsic", torch.zeros(2), 0.0, torch.zeros(1), move)
            refused = not check_motion(
                move, tt.task.dt, tt.task.joint_limits, tt.task.velocity_limits, policy
            ).ok
            if refused:
                with pytest.raises(MotionRefused, match="refused: joint 0"):
                    modality.execute(learn_proposal)
                try:
                    step.execute(move)
                except Exception as exc:  # the step stops before any movement (Pending)
                    assert type(exc).__name__ == "Pending"
                assert CALLS == [] and step.record["refused"] and step.record["stop"]
                assert modality.last_motion.record() == {
                    k: step.record[k] for k in ("motion", "time_scale", "clipped", "refused")
                }
                continue
            learned = modality.execute(learn_proposal)
            taught = step.execute(move)
            assert len(CALLS) == 2 and np.array_equal(CALLS[0], CALLS[1])  # the same movement
            record = {k: step.record[k] for k in ("motion", "time_scale", "clipped", "refused")}
            assert modality.last_motion.record() == record
            assert learned.shape == taught.shape == (40, 4)
            if move is outside:  # only under "clip": clipped into the limits, and said so
                assert policy == "clip" and record["clipped"] > 0 and "clipped" in record["motion"]
                assert CALLS[0][:, 0].max() <= 1.0
            if move is fast and policy == "refuse":  # slowed down, never clipped
                assert record["time_scale"] > 1.0 and record["clipped"] == 0
                assert CALLS[0].shape[0] > 40
                assert (np.abs(np.diff(CALLS[0], axis=0)) / tt.task.dt <= 0.5).all()
            if move is slow:
                assert record["time_scale"] == 1.0 and record["clipped"] == 0
                assert np.array_equal(CALLS[0], slow.numpy())


def test_learn_reports_the_limit_check_of_every_robot_trial(session):
    from torchpromp import active
    from torchpromp.teach import _recorded

    _robot_session(session, "\n[limits]\nvelocity = [0.4, 0.4]\n")
    tt = load_teaching_task(session)
    _, _, data = _recorded(session, tt)
    task = tt.task.replace(execute=lambda r: torch.as_tensor(toy_execute(r.numpy(), tt.task.dt)))
    result = active.learn(task, data, strategy="intrinsic", n_iterations=1, seed=0, n_basis=6)
    record = result.records[-1]
    assert record["modality"] == "intrinsic" and record["refused"] is False
    assert {"motion", "time_scale", "clipped"} <= set(record)
    assert ("time-scaled" in record["motion"]) == (record["time_scale"] > 1)
    assert "motion" not in result.records[0]


def test_task_file_keys_are_named_with_what_is_valid(tmp_path):
    cases = [
        ("n_steps = 40", "n_steps = 1", r"'n_steps' must be an integer >= 2; got 1"),
        ("n_steps = 40", "n_steps = 2.5", r"'n_steps' must be an integer >= 2; got 2.5"),
        ("n_basis = 6", 'n_basis = 6\nseed = "x"', r"'seed' must be an integer >= 0; got 'x'"),
        ("n_basis = 6", "n_basis = 6\nseed = -1", r"'seed' must be an integer >= 0; got -1"),
        ("high = [1.0, 1.0]", "high = [1, 1, 1]", r"'goal.high' must be a list of 2 numbers"),
        ("duration = 2.0", 'duration = "2s"', r"'duration' must be a number of seconds > 0.*'2s'"),
        ('units = "m"', 'units = "m"\n[limits]\npolicy = "squash"', r"'limits.policy' must be one"),
    ]
    for old, new, message in cases:
        assert old in TASK
        (tmp_path / "task.toml").write_text(TASK.replace(old, new))
        with pytest.raises(ValueError, match=r"task.toml: " + message):
            load_teaching_task(tmp_path)
    (tmp_path / "task.toml").write_text(TASK.replace("n_steps = 40", "n_steps = 40.0"))
    assert load_teaching_task(tmp_path).task.n_steps == 40  # a whole float is a count


def test_a_bad_csv_is_blamed_on_its_own_file(session):
    (session / "a_bad.csv").write_text(
        "time,x.0,x.1\n0,1,2\n1,2,3\n"
    )  # sorts before the good files
    with pytest.raises(ValueError, match=r"a_bad.csv, line 1: columns \['x.0', 'x.1'\]") as info:
        teach_step(session, once=True, echo=lambda s: None)
    assert "person_" not in str(info.value)
    (session / "a_bad.csv").write_text("time,arm.0,arm.1,cup.0,cup.1\n0,1,2,3,4\n0,1,2,3,4\n")
    with pytest.raises(ValueError, match=r"a_bad.csv, line 3: time"):
        teach_step(session, once=True, echo=lambda s: None)


def test_a_bad_csv_dropped_while_waiting_is_named_once(session):
    from torchpromp.teach import _wait_for_new_file

    tt = load_teaching_task(session)
    (session / "z_new.csv").write_text("time,arm.0\n0,1\n1,2\n")
    said: list[str] = []
    with pytest.raises(TimeoutError):
        _wait_for_new_file(
            session, tt, {"person_000.csv", "person_001.csv"}, 0.02, 0.3, said.append
        )
    assert len(said) == 1 and "z_new.csv, line 1: columns ['arm.0']" in said[0]


def test_the_command_names_the_folder(tmp_path, monkeypatch):
    missing = tmp_path / "does_not_exist"
    result = runner.invoke(app, ["teach", str(missing), "--once"])
    assert result.exit_code == 2 and f"{missing} does not exist" in result.output
    assert "has no task file" not in result.output

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    import torchpromp.teach

    monkeypatch.setattr(torchpromp.teach, "teach_step", interrupted)
    stopped = runner.invoke(app, ["teach", str(tmp_path)])
    assert stopped.exit_code == 130
    assert (
        f"run `torchpromp teach {tmp_path}` again" in stopped.output
        and "FOLDER" not in stopped.output
    )


@pytest.mark.parametrize("where", ["session", "cwd"])
def test_the_executor_module_is_found_in_the_session_folder_or_the_working_directory(
    tmp_path, monkeypatch, where
):
    session, elsewhere = tmp_path / "session", tmp_path / "elsewhere"
    session.mkdir()
    elsewhere.mkdir()
    module = f"my_robot_in_{where}"  # one name per case: an imported module stays cached
    folder = session if where == "session" else elsewhere
    (folder / f"{module}.py").write_text("def execute(q, dt):\n    return q\n")
    executor = f'robot = "arm"\nexecutor = "{module}:execute"'
    (session / "task.toml").write_text(TASK.replace('robot = "arm"', executor))
    monkeypatch.chdir(elsewhere)
    monkeypatch.setattr(sys, "path", list(sys.path))
    assert str(folder) not in sys.path and module not in sys.modules
    try:
        execute = load_teaching_task(session).load_executor()
        assert execute.__module__ == module
        assert Path(sys.modules[module].__file__).resolve().parent == folder.resolve()
    finally:
        sys.modules.pop(module, None)
    (session / "task.toml").write_text(
        TASK.replace('robot = "arm"', executor.replace(module, "no_robot"))
    )
    with pytest.raises(
        ValueError,
        match=r"task.toml: executor 'no_robot:execute': no module 'no_robot' \(in .*session",
    ):
        load_teaching_task(session).load_executor()
