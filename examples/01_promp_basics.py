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
# # 01 — ProMP basics and via-point conditioning
#
# This notebook walks through the bottom layers of torchpromp on synthetic data:
#
# 1. the normalised RBF basis (`tp.RBFBasis`) and least-squares ProMP weights;
# 2. a `tp.BayesianProMP` — a variational Bayesian GMM over the weights — fitted to *multimodal*
#    demonstrations;
# 3. via-point conditioning: the posterior predictive is a Student-t mixture, and conditioning it
#    on a via-point is closed-form and batched.
#
# Everything is float64 and runs in a few seconds on one core.

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import torch

import torchpromp as tp

torch.manual_seed(0)
gen = torch.Generator().manual_seed(0)

# %% [markdown]
# ## The basis
#
# `RBFBasis(n_basis=M, n_steps=T)` holds the `(T, M)` matrix $\Phi^{1d}$ of normalised Gaussian
# bumps. The default `centers="margin"` spreads the centres over $[-2\sqrt h, T-1+2\sqrt h]$;
# `centers="paper"` is the paper's literal (degenerate) choice — compare the ranks.

# %%
T, M = 100, 10
basis = tp.RBFBasis(n_basis=M, n_steps=T)
paper = tp.RBFBasis(n_basis=M, n_steps=T, centers="paper")
print("rank (margin):", basis.rank(), " rank (paper):", paper.rank())

fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
axes[0].plot(basis.matrix.numpy())
axes[0].set_title('centers="margin" (default)')
axes[1].plot(paper.matrix.numpy())
axes[1].set_title('centers="paper" (degenerate)')
for ax in axes:
    ax.set_xlabel("time step")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Fitting weights and reconstructing
#
# `basis.fit(traj)` maps trajectories `(..., T, D)` to dimension-major weights `(..., D·M)`
# (a batched ridge-regularised least-squares solve); `basis.trajectory(w)` maps them back.

# %%
t = torch.linspace(0, 1, T, dtype=torch.float64)
signal = torch.stack([torch.sin(2 * torch.pi * t) * t, torch.cos(3 * t)], -1)  # (T, 2)
w = basis.fit(signal)                                                            # (2 * M,)
recon = basis.trajectory(w)                                                      # (T, 2)
print("weights:", tuple(w.shape), " max reconstruction error:", float((recon - signal).abs().max()))

plt.figure(figsize=(5, 3))
for j, name in enumerate(["dim 0", "dim 1"]):
    plt.plot(t, signal[:, j], "k", lw=3, alpha=0.3)
    plt.plot(t, recon[:, j], "--", label=f"{name}: ProMP reconstruction (grey: signal)")
plt.xlabel("t")
plt.legend()
plt.show()

# %% [markdown]
# ## Synthetic multimodal demonstrations
#
# Each demonstration has two state dimensions: a "robot" coordinate $q(t)$ and an "object"
# coordinate that follows it, $y(t) = 2q(t) + 0.1t$. Two movement styles reach the same range of
# final object positions: a direct sine-shaped reach and a movement that first swings back.
# The final object position $y(T-1)$ plays the role of the *goal*.

# %%
def demonstration(goal: float, style: int, generator: torch.Generator) -> torch.Tensor:
    """(T, 2) trajectory [q, y] whose object coordinate ends at ``goal``."""
    end = (goal - 0.1) / 2                                   # q(T-1) so that y(T-1) = goal
    bump = torch.sin(torch.pi * t) * (0.6 + 0.1 * torch.randn((), generator=generator, dtype=torch.float64))
    shape = t ** 2 if style == 0 else t ** 3
    q = end * shape + (bump if style == 0 else -bump)
    return torch.stack([q, 2 * q + 0.1 * t], -1)


n_demos = 30
goals = 0.5 + 1.5 * torch.rand(n_demos, generator=gen, dtype=torch.float64)   # goals in [0.5, 2]
styles = torch.arange(n_demos) % 2
demos = torch.stack([demonstration(float(g), int(s), gen) for g, s in zip(goals, styles)])  # (30, T, 2)

fig, axes = plt.subplots(1, 2, figsize=(10, 3))
for demo, s in zip(demos, styles):
    axes[0].plot(t, demo[:, 0], color=f"C{int(s)}", alpha=0.6)
    axes[1].plot(t, demo[:, 1], color=f"C{int(s)}", alpha=0.6)
axes[0].set_title("robot q(t)")
axes[1].set_title("object y(t); its final value is the goal")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## A Bayesian ProMP
#
# `BayesianProMP(basis, blocks=...)` names contiguous state dimensions (here one "robot" and one
# "object" dimension), fits the weights of every demonstration and a variational Bayesian GMM
# (the paper's priors: covariance prior $0.1^2 I$, mean precision $10^{-4}$, at most 5 components).
# Its posterior predictive `model.predictive_` is a `StudentTMixture` over all $D\cdot M$ weights.

# %%
model = tp.BayesianProMP(basis, blocks={"robot": 1, "object": 1}, n_components=2, random_state=0).fit(demos)
print(model.predictive_)
print("component weights:", model.predictive_.weights.numpy().round(3))
print("predictive df:", model.predictive_.df.numpy().round(1))
print("BGMM converged:", model.bgmm_.converged_, "after", model.bgmm_.n_iter_, "iterations")

# samples of the unconditioned predictive, mapped to trajectories
w_samples = model.predictive_.sample((20,), generator=gen)            # (20, 2M)
traj_samples = basis.trajectory(w_samples)                             # (20, T, 2)
plt.figure(figsize=(5, 3))
plt.plot(t, traj_samples[..., 0].T, color="0.5", alpha=0.5)
plt.title("samples of the predictive (robot dimension)")
plt.show()

# %% [markdown]
# ## Conditioning on a goal (a via-point on another block)
#
# `goal = tp.Goal("object", dims=0, step=-1)` says where the goal is read (dim 0 of block "object"
# at the last step); `model.condition_on_goal(values, goal, output="robot")` builds the joint
# t-mixture of $[w_{robot}; A w]$, with $A$ the basis rows of the object at the last step, and
# conditions it on $A w = $ goal. A batch of goals is one call; the result has batch shape
# `goals.shape[:-1]`. Both modes survive conditioning: the conditional is still a two-component
# mixture, and its component weights tell how likely each style is for that goal.

# %%
query = torch.tensor([[0.8], [1.6]], dtype=torch.float64)               # two goals, (2, 1)
goal = tp.Goal("object", dims=0, step=-1)
cond = model.condition_on_goal(query, goal, output="robot")
print(cond, "weights per goal:\n", cond.weights.numpy().round(3))

samples = cond.sample((15,), generator=gen)                            # (15, 2, M)
robot_traj = basis.trajectory(samples)[..., 0]                          # (15, 2, T)
best = model.map_trajectory(query, goal, output="robot")[..., 0]        # (2, T)

fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
for j, ax in enumerate(axes):
    ax.plot(t, robot_traj[:, j].T, color="C2", alpha=0.4)
    ax.plot(t, best[j], "k", lw=2, label="MAP trajectory")
    target_q = (float(query[j]) - 0.1) / 2
    ax.plot([1.0], [target_q], "r*", ms=14, label="implied via-point q(T-1)")
    ax.set_title(f"robot trajectories given goal y(T-1) = {float(query[j]):.1f}")
    ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## A via-point on the robot itself
#
# The same machinery works at the distribution level: push the predictive of the robot block
# through $[I; A]$ with `affine` (a tiny `noise` keeps the stacked map full rank, the usual ProMP
# via-point noise) and condition on the last rows. Here the robot must pass through
# $q = -0.4$ at $t = 0.3$ — a point only the "swing back" style visits.

# %%
robot_mix = model.marginal("robot")                                    # StudentTMixture over M weights
A = basis.via_point_map(times=[30], dims=[0], n_dims=1)                 # (1, M)
joint = robot_mix.affine(torch.cat([torch.eye(M, dtype=torch.float64), A]), noise=1e-6)
via = joint.condition([M], torch.tensor([-0.4], dtype=torch.float64))  # over the M robot weights
print("style weights given the via-point:", via.weights.numpy().round(3))

via_traj = basis.trajectory(via.sample((20,), generator=gen))[..., 0]  # (20, T)
plt.figure(figsize=(5, 3))
plt.plot(t, via_traj.T, color="C1", alpha=0.5)
plt.plot(t[30], -0.4, "r*", ms=14, label="via-point")
plt.title("robot trajectories through a via-point")
plt.legend()
plt.show()
