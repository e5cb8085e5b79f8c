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
# # 03 — Active imitation on the Panda simulator
#
# The benchmark of the paper: a simulated Franka Emika Panda holds a can and releases it at a
# fixed step; a movement is *placing* when the goal is reachable and *throwing* beyond. The robot
# learns a goal-conditioned policy from demonstrations: its ProMP is conditioned on the final can
# position $(x, y)$ and executes the most probable joint trajectory.
#
# **Alg 1 (active imitation)** asks the demonstrator for the goal where the model's epistemic
# uncertainty about the robot movement is largest. Here the demonstrator is the
# `DatabaseOracle`: it answers with the pre-computed demonstration nearest to the requested goal
# (as the paper does). We run a few iterations from 2 demonstrations and compare with goals drawn
# at random. Needs the `sim` extra (pybullet, pytorch-kinematics); about 1.5 minutes on 2 free
# cores (63 s of CPU time), several minutes when the cores are busy.

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.patches import Rectangle

import torchpromp as tp
from torchpromp import active, sim

torch.manual_seed(0)
SEED, N_ITER = 0, 5

# %% [markdown]
# ## The demonstration database
#
# `sim.load_database("small")` ships with the package: 12 placing and 12 throwing
# demonstrations, each a `(639, 10)` state trajectory (7 joint angles, then the can's xyz).
# `"full"` is the paper's 200 + 260 demonstrations (generated and cached on first use).

# %%
db = sim.load_database("small")
kinds, counts = np.unique(db.kinds, return_counts=True)
print(len(db), "demonstrations:", tuple(db.trajectories.shape), " kinds:", dict(zip(kinds.tolist(), counts.tolist())))
task = sim.panda_throw_task(demonstrator=db, env=None, cost_grid=None)   # the benchmark as a tp.Task
print("goal box (row 0 lower, row 1 upper) =", task.goal_bounds.tolist(), " release step:", sim.RELEASE_STEP)
print(f"oracle landing error: median {1000 * float(db.errors.median()):.1f} mm")

(x0, y0), (x1, y1) = task.goal_bounds.tolist()


def goal_space_axes(ax):
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.93", zorder=0))
    for kind, marker in (("place", "s"), ("throw", "^")):
        g = db.goals[db.kinds == kind]
        ax.scatter(g[:, 0], g[:, 1], marker=marker, s=18, color="0.6", label=f"database ({kind})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
goal_space_axes(axes[0])
axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=2)
axes[0].set_title("final can positions of the demonstrations")
for i, kind in ((0, "place"), (len(db) - 1, "throw")):
    axes[1].plot(db.trajectories[i, :, :7], color="C0" if kind == "place" else "C1", alpha=0.7)
axes[1].axvline(sim.RELEASE_STEP, color="k", ls=":")
axes[1].set_title("joint angles of one place (blue) and one throw (orange)")
axes[1].set_xlabel("step")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Model, oracle, task cost
#
# The model is a `BayesianProMP` with 30 RBFs per dimension (300 weights) and the library's
# defaults (components chosen by BIC, priors from the data);
# it is refitted from scratch with the same seed after every new demonstration (deterministic
# refits). The **task cost** executes the MAP movement for each goal of a 5 × 5 grid over the goal
# space in the simulator and averages the distance between where the can lands and the goal.

# %%
basis = tp.RBFBasis(n_basis=30, n_steps=sim.N_STEPS)
env = sim.PandaThrowEnv()                      # pybullet DIRECT, reused for every rollout


def make_model(trajectories):
    return tp.BayesianProMP(basis, blocks=sim.PANDA_BLOCKS, random_state=SEED).fit(trajectories)


def evaluate(model):
    return {"task_cost": sim.task_cost(model, grid=5, env=env).mean}


init = np.random.default_rng(SEED).choice(len(db), 2, replace=False)
initial = db.trajectories[init]
print("initial demonstrations:", db.kinds[init], db.goals[init].numpy().round(2).tolist())

# %% [markdown]
# ## The Alg 1 objective
#
# `active.ImitationObjective(model, task)` maps goals `(n, 2)` to the entropy lower bound of the
# epistemic part of $p(w_{robot} \mid \text{final can } xy = g)$; `torchpromp.optim.maximize`
# finds its maximum over the goal box (gradient ascent from many starts plus the box corners).

# %%
model0 = make_model(initial)
objective = active.ImitationObjective(model0, task)
goal, value = tp.optim.maximize(objective, objective.bounds, method="gradient", seed=SEED)
print(f"Alg 1 asks for goal {goal.numpy().round(3)} (bound {value:.1f} nats)")

gx, gy = torch.meshgrid(torch.linspace(x0, x1, 60, dtype=torch.float64),
                        torch.linspace(y0, y1, 30, dtype=torch.float64), indexing="xy")
with torch.no_grad():
    surface = objective(torch.stack([gx, gy], -1))
fig, ax = plt.subplots(figsize=(7, 3))
c = ax.contourf(gx, gy, surface, levels=30, cmap="viridis")
fig.colorbar(c, label="epistemic lower bound (nats)")
ax.scatter(db.goals[init, 0], db.goals[init, 1], marker="*", s=150, color="w", edgecolor="k", label="initial demos")
ax.scatter(*goal, marker="X", s=120, color="r", label="argmax")
ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
ax.set_xlim(x0 - 0.05, x1 + 0.05)
ax.set_ylim(y0 - 0.05, y1 + 0.05)
ax.set_aspect("equal")
plt.show()

# %% [markdown]
# ## A few iterations: active vs random goals
#
# `active.Learner` runs the loop: propose a query with the modality, ask the oracle, refit,
# evaluate. `ImitationModality(oracle, selection="active", task=task)` is Alg 1; `selection="random"` is the
# paper's random-goal baseline. Both start from the same two demonstrations.

# %%
records = {}
for selection in ("active", "random"):
    oracle = sim.DatabaseOracle(db)
    modality = active.ImitationModality(oracle, selection=selection, task=task)
    learner = active.Learner(task, initial, {"imitation": modality}, "imitation", make_model=make_model,
                             n_iterations=N_ITER, evaluate=evaluate, seed=SEED)
    records[selection] = learner.run().records

print("iteration | task cost active | task cost random   (m)")
for a, r in zip(records["active"], records["random"]):
    print(f"{a['iteration']:9d} | {a['task_cost']:16.3f} | {r['task_cost']:16.3f}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 3.4))
for selection, color in (("active", "C3"), ("random", "C0")):
    rec = records[selection]
    axes[0].plot([r["iteration"] for r in rec], [r["task_cost"] for r in rec], "o-", color=color, label=selection)
axes[0].set_xlabel("iteration (new demonstrations)")
axes[0].set_ylabel("task cost (m)")
axes[0].legend()
axes[0].grid(alpha=0.3)

ax = axes[1]
goal_space_axes(ax)
ax.scatter(db.goals[init, 0], db.goals[init, 1], marker="*", s=150, color="k", label="initial demos")
for selection, color in (("active", "C3"), ("random", "C0")):
    asked = np.array([r["query"] for r in records[selection][1:]])
    got = np.array([r["outcome"][:2] for r in records[selection][1:]])
    ax.scatter(asked[:, 0], asked[:, 1], marker="x", color=color, label=f"{selection}: requested goal")
    ax.scatter(got[:, 0], got[:, 1], facecolor="none", edgecolor=color, s=60, label=f"{selection}: demo received")
    for i, (a, g) in enumerate(zip(asked, got), start=1):
        ax.annotate(str(i), a, fontsize=7, color=color, xytext=(3, 3), textcoords="offset points")
        ax.plot([a[0], g[0]], [a[1], g[1]], color=color, lw=0.6)
ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
ax.set_title("goals chosen over the goal space")
plt.tight_layout()
plt.show()

# %% [markdown]
# Alg 1 goes for the corners and edges of the goal space first (the epistemic uncertainty grows
# away from the data, so its maxima lie on the boundary), then into the parts of the goal space
# that no demonstration covers yet. With a database oracle the demonstration received is the
# nearest one in the database, so requested and received goals differ. One run of 5 iterations
# per strategy is an anecdote; `torchpromp reproduce fig4` runs the paper's 20 repetitions of 20
# iterations.
