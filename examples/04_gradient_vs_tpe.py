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
# # 04 — Gradient ascent vs TPE for the acquisition
#
# The paper maximises its acquisition with hyperopt's TPE (100 evaluations). In torchpromp every
# acquisition is a batched, differentiable torch function, so it can be maximised by gradient
# ascent from many starts at once. `torchpromp.optim.maximize(f, bounds, method=...)` offers
#
# * `"newton"` (default): batched multi-start projected Newton ascent (the best 8 of 2048 Sobol
#   points and the box corners; each iteration is one batched call that also holds the
#   finite-difference stencils of the Hessians, so curvature costs no extra sequential calls);
# * `"gradient"`: batched multi-start projected gradient ascent (the best 16 of 256 Sobol points
#   and the corners, first-order steps);
# * `"botorch"`: BoTorch's `optimize_acqf` (L-BFGS-B), when the `bo` extra is installed;
# * `"tpe"`: hyperopt TPE with 100 evaluations, as in the paper;
# * `"random"`: 1000 uniform random points.
#
# Here we compare them on a real Alg 1 objective: a `BayesianProMP` fitted to demonstrations of
# the Panda database, conditioned on the final can position.

# %%
# %matplotlib inline
import time

import matplotlib.pyplot as plt
import numpy as np
import torch

import torchpromp as tp
from torchpromp import active, optim, sim

torch.manual_seed(0)
SEED = 0

# %% [markdown]
# ## An Alg 1 objective
#
# Six demonstrations (three placing, three throwing) give a model with 5 components and a
# multimodal acquisition surface: low near every demonstration's goal, high between and beyond.

# %%
db = sim.load_database("small")
rng = np.random.default_rng(SEED)
index = np.r_[rng.choice(np.flatnonzero(db.kinds == "place"), 3, replace=False),
              rng.choice(np.flatnonzero(db.kinds == "throw"), 3, replace=False)]
model = tp.BayesianProMP(tp.RBFBasis(30, sim.N_STEPS), blocks=sim.PANDA_BLOCKS, random_state=SEED).fit(db.trajectories[index])
objective = active.ImitationObjective(model, sim.panda_throw_task(None, None, None))
print("components:", model.n_components_, " box (row 0 lower, row 1 upper):\n", objective.bounds)

# %% [markdown]
# A dense grid gives a reference maximum (on the grid) to measure every method against.

# %%
(x0, x1), (y0, y1) = sim.GOAL_SPACE
gx, gy = torch.meshgrid(torch.linspace(x0, x1, 116, dtype=torch.float64),
                        torch.linspace(y0, y1, 61, dtype=torch.float64), indexing="xy")
with torch.no_grad():
    surface = objective(torch.stack([gx, gy], -1))                       # (61, 116)
grid_best = float(surface.max())
print(f"grid maximum {grid_best:.2f} nats over {surface.numel()} points")

# %% [markdown]
# ## Running the optimisers
#
# Each call returns an `OptimizationResult` that unpacks as `x_best, f_best`, with the number of
# objective evaluations and the history of the best value against evaluations. Wall times are
# for this machine (run on a loaded 2-core machine they vary; the ratios are what matter).

# %%
methods = ["newton", "gradient", "tpe", "random"]
if "botorch" in optim.available_methods():
    try:
        import botorch  # noqa: F401 - optional extra
        methods.insert(2, "botorch")
    except ImportError:
        pass

results, seconds = {}, {}
for method in methods:
    optim.maximize(objective, objective.bounds, method=method, seed=SEED)    # warm-up (imports, caches)
    start = time.perf_counter()
    results[method] = optim.maximize(objective, objective.bounds, method=method, seed=SEED)
    seconds[method] = time.perf_counter() - start

print(f"{'method':>9} | {'value':>9} | {'gap to grid max':>15} | {'evaluations':>11} | {'seconds':>7} | x_best")
for method, res in results.items():
    print(f"{method:>9} | {res.value:9.2f} | {grid_best - res.value:15.3f} | {res.n_evaluations:11d} | "
          f"{seconds[method]:7.3f} | {np.round(res.x.numpy(), 3)}")

# %% [markdown]
# A negative gap means the method found a point better than any grid point (typically exactly on
# the boundary or a corner, where these maxima tend to lie).
#
# ## Where the optima are

# %%
colors = {"newton": "C4", "gradient": "C3", "botorch": "C1", "tpe": "C0", "random": "C2"}
markers = {"newton": "D", "gradient": "X", "botorch": "P", "tpe": "o", "random": "s"}
levels = torch.linspace(float(surface.quantile(0.2)), grid_best, 30)     # colour the upper 80 %
fig, axes = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [2, 1]})
for ax, (xlim, ylim) in zip(axes, [((x0, x1), (y0, y1)), ((x1 - 0.25, x1), (y1 - 0.2, y1))]):
    c = ax.contourf(gx, gy, surface.clamp(min=float(levels[0])), levels=levels, cmap="viridis", extend="min")
    ax.scatter(db.goals[index, 0], db.goals[index, 1], marker="*", s=120, color="w", edgecolor="k",
               label="demonstrations")
    for method, res in results.items():
        ax.scatter(*res.x.numpy(), marker=markers[method], s=110, color=colors[method], edgecolor="k",
                   label=f"{method}: {res.value:.1f}", clip_on=False, zorder=3)
    ax.set_xlim(xlim[0] - 0.02, xlim[1] + 0.02)
    ax.set_ylim(ylim[0] - 0.02, ylim[1] + 0.02)
    ax.set_aspect("equal")
    ax.set_xlabel("goal x (m)")
    ax.set_ylabel("goal y (m)")
axes[1].set_title("zoom on the maximum")
fig.colorbar(c, ax=axes, label="epistemic lower bound (nats)")
axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.6, -0.18), ncol=5)
plt.show()

# %% [markdown]
# ## Best value against the number of evaluations
#
# `result.history` records the best value after each batch of evaluations. The two local methods
# spend their first evaluations on one batch of Sobol points and corners, then on batched steps —
# Newton's calls are wider (stencils) and fewer; TPE and random search evaluate one point at a time.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
for method, res in results.items():
    h = res.history
    axes[0].step(h.evaluations, h.values, where="post", marker=".", color=colors[method], label=method)
    axes[1].step(h.seconds, h.values, where="post", marker=".", color=colors[method], label=method)
for ax, label in zip(axes, ("objective evaluations", "seconds")):
    ax.axhline(grid_best, color="k", ls=":", lw=1, label="grid maximum")
    ax.set_xscale("log")
    ax.set_xlabel(label)
    ax.set_ylabel("best value so far (nats)")
    lo = min(float(r.history.values[r.history.values > -float("inf")].min()) for r in results.values())
    ax.set_ylim(lo - 5, grid_best + 0.1 * abs(grid_best) + 5)
    ax.grid(alpha=0.3)
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Across seeds
#
# One run proves little; repeat each method over a few seeds (each a different set of Sobol
# starts / TPE draws / random points).

# %%
seeds = range(5)
table = {m: [optim.maximize(objective, objective.bounds, method=m, seed=s).value for s in seeds] for m in methods}
best = max(max(v) for v in table.values())
print(f"{'method':>9} | median gap to the best value found | worst gap")
for method, values in table.items():
    gaps = best - np.array(values)
    print(f"{method:>9} | {np.median(gaps):34.3f} | {gaps.max():9.3f}")

# %% [markdown]
# On acquisition surfaces like this one the maximum lies on the boundary of the goal box, often in
# a corner, with local maxima between the demonstrations. The batched local methods (projected,
# so they reach the boundary exactly, and seeded with the box corners) and BoTorch reach the best
# value in every run, in a small fraction of TPE's time; TPE with the paper's 100 evaluations and
# random search with 1000 points stop short of it, by an amount that varies from seed to seed.
# `benchmarks/acquisition.py` measures this over 20 fitted models.
