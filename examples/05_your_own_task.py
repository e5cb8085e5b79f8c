# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 05 — Your own task
#
# Active learning in torchpromp needs no simulator and no robot class: a task is a
# `torchpromp.Task` — the layout of a recorded trajectory, the goal, the goal box, the timing and
# limits — plus plain Python callables that say where new data comes from. This notebook builds
# one from scratch and runs the paper's three algorithms on it:
#
# * **Alg 1** (active imitation): ask the demonstrator for the goal of highest epistemic entropy;
# * **Alg 2** (active intrinsic motivation): try a movement of the robot's own;
# * **Alg 3**: choose between the two by their expected entropy reduction.
#
# The task: a **point mass** pulled by a commanded 2-D position (the "robot" block). The mass
# follows the command with a first-order lag, and where it ends is the goal (block "object",
# dims 0 and 1, last step). A demonstrator draws a path to a goal — bending left or right, so the
# demonstrations have two styles — and the "executor" simulates the lag.

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import torch

import torchpromp as tp

torch.manual_seed(0)
T, LAG = 40, 0.25
START = torch.tensor([-1.5, 0.0], dtype=torch.float64)
s = torch.linspace(0.0, 1.0, T, dtype=torch.float64)
RAMP, BUMP = s**2 * (3 - 2 * s), torch.sin(torch.pi * s)


def follow(command):
    """The mass under x[t+1] = x[t] + LAG (command[t+1] - x[t]), starting at command[0]."""
    x = [command[0]]
    for t in range(1, command.shape[0]):
        x.append(x[-1] + LAG * (command[t] - x[-1]))
    return torch.stack(x)


GAIN_RAMP = float(follow(RAMP[:, None])[-1, 0])    # where the lagging mass ends for a unit ramp
GAIN_BUMP = float(follow(BUMP[:, None])[-1, 0])
calls = {"n": 0}


def demonstrate(goal):
    """A person: a smooth path that bends to one side and lands the mass on ``goal`` (2,)."""
    calls["n"] += 1
    bend = torch.tensor([0.0, 0.5 if calls["n"] % 2 else -0.5], dtype=torch.float64)
    amplitude = (goal - START - GAIN_BUMP * bend) / GAIN_RAMP
    command = START + RAMP[:, None] * amplitude + BUMP[:, None] * bend
    return torch.cat([command, follow(command)], -1)          # (T, 4): command xy, mass xy


def execute(command):
    """The robot: run a commanded path (T, 2) and measure where the mass went -> (T, 4)."""
    return torch.cat([command, follow(command)], -1)


# %% [markdown]
# ## The task
#
# Blocks in the order of a trajectory's columns, the robot block, the goal `(block, dims)`, the
# goal box as a `(2, q)` tensor (row 0 lower corner, row 1 upper), the number of steps, and the
# callables. Every field is validated here; every output of the callables when it is used.

# %%
def cost(model):
    """Mean distance between a goal and where the mass lands under the model's MAP command."""
    goals = task.grid(4)
    commands = model.goal_policy(goals, task)          # (16, T, 2)
    landed = torch.stack([task.goal_of(execute(c)) for c in commands])
    return {"task_cost": float((landed - goals).norm(dim=-1).mean())}


task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
               goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), n_steps=T, dt=0.05,
               velocity_limits=torch.tensor([30.0, 30.0]),
               demonstrate=demonstrate, execute=execute, cost=cost, name="point_mass")
print(task.name, task.blocks, "goal:", task.goal, "q =", task.goal_size)

# %% [markdown]
# Bad input is caught with a message that names the field:

# %%
for bad in [dict(goal=("object", (0, 2))), dict(goal_bounds=torch.tensor([[1.0, -1.0], [1.0, 1.0]]))]:
    try:
        task.replace(**bad)
    except ValueError as exc:
        print("ValueError:", exc)

# %% [markdown]
# ## Three demonstrations, then learn
#
# `tp.active.learn` builds the `BayesianProMP` for the task's blocks, the modalities the task
# supports (imitation because it has `demonstrate`, intrinsic motivation because it has
# `execute`), runs the strategy and returns the records, the final model and every trajectory.

# %%
init_goals = torch.tensor([[-0.6, 0.5], [0.7, -0.4], [0.2, 0.8]], dtype=torch.float64)
demos = torch.stack([demonstrate(g) for g in init_goals])

results = {}
for strategy in ("imitation", "intrinsic", "active"):
    calls["n"] = 0
    results[strategy] = tp.active.learn(task, demos, strategy=strategy, n_iterations=4, seed=0, n_basis=6)
    rec = results[strategy].records
    print(f"{strategy:>10}: modalities {[r['modality'] for r in rec[1:]]}, "
          f"task cost {rec[0]['task_cost']:.3f} -> {rec[-1]['task_cost']:.3f}")

result = results["active"]
print("trajectories gathered:", tuple(result.trajectories.shape))

# %% [markdown]
# Alg 3's records carry the expected entropy reduction of each modality and the margin of the
# choice:

# %%
for r in result.records[1:]:
    print(r["iteration"], r["modality"], f"EER imitation {r['eer_imitation']:.3f}",
          f"intrinsic {r['eer_intrinsic']:.3f}", f"margin {r['margin']:.3f}")

# %% [markdown]
# ## What was learned
#
# Left: the task cost per iteration of each strategy. Right: the paths the model commands for
# four new goals (MAP trajectories), and where the mass ends.

# %%
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
for strategy, res in results.items():
    ax1.plot([r["iteration"] for r in res.records], [r["task_cost"] for r in res.records], marker="o",
             label=strategy)
ax1.set_xlabel("iteration")
ax1.set_ylabel("task cost")
ax1.legend()
test_goals = torch.tensor([[-0.8, -0.8], [0.8, 0.8], [0.9, -0.5], [-0.2, 0.1]], dtype=torch.float64)
for g, command in zip(test_goals, result.model.goal_policy(test_goals, task)):
    traj = execute(command)
    ax2.plot(traj[:, 0], traj[:, 1], color="0.6", lw=1)
    ax2.plot(traj[:, 2], traj[:, 3], color="tab:blue")
    ax2.scatter(*g, marker="*", s=120, color="tab:orange")
lo, hi = task.goal_bounds
ax2.add_patch(plt.Rectangle(lo.tolist(), *(hi - lo).tolist(), fill=False, ls="--"))
ax2.set_title("command (grey), mass (blue), goals (stars)")
ax2.set_aspect("equal")
fig.tight_layout()

# %% [markdown]
# ## One step at a time
#
# `tp.active.Learner` is the loop behind `learn`: `step()` runs one iteration and returns its
# record, so a front end can show progress or pause between queries. A demonstrator or executor
# that raises stops the step with that same error; the data gathered so far travels with it
# (`exc.partial_result`) and stays in the learner.

# %%
learner = tp.active.Learner(task, demos, tp.active.task_modalities(task), "active",
                            make_model=lambda d: task.make_model(n_basis=6).fit(d), evaluate=task.run_cost)
print(learner.step()["modality"], learner.trajectories.shape)


def broken(goal):
    raise ConnectionError("the demonstrator left")


stubborn = tp.active.Learner(task.replace(demonstrate=broken), demos,
                             tp.active.task_modalities(task.replace(demonstrate=broken)), "imitation",
                             make_model=lambda d: task.make_model(n_basis=6).fit(d))
try:
    stubborn.step()
except ConnectionError as exc:
    print("stopped:", exc, "- kept", tuple(exc.partial_result.trajectories.shape))
