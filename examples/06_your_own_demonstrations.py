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
# # 06 — Your own demonstrations
#
# Recorded demonstrations rarely come on one fixed time grid: each has its own length, its own
# time stamps and its own duration. This notebook
#
# 1. generates eight variable-length, irregularly time-stamped demonstrations of a 2-D reaching
#    movement (a hand's `x, y` in metres), writes them as a folder of CSV files and reads them back;
# 2. fits a `tp.BayesianProMP` to them as recorded (`fit(trajectories, times=...)`), with the number
#    of components chosen from the data (`n_components="bic"`);
# 3. conditions on three via points **in one call** (`condition_on_via_points`), exactly;
# 4. plots the mean ± 2σ of position *and velocity* (analytic basis derivatives), before and after
#    conditioning.

# %%
# %matplotlib inline
import tempfile

import matplotlib.pyplot as plt
import numpy as np
import torch

import torchpromp as tp
from torchpromp import demos as dm

rng = np.random.default_rng(0)

# %% [markdown]
# ## Recorded demonstrations
#
# Each demo lasts 1.6–2.4 s and is sampled at about 100 Hz with jitter, so the demos have different
# lengths and uneven time stamps. The movement: from near the origin to near `(1.0, 0.2)` m,
# bulging upwards by a demo-specific height.

# %%
trajectories, times = [], []
for _ in range(8):
    duration = rng.uniform(1.6, 2.4)
    stamps = np.cumsum(rng.uniform(0.007, 0.013, int(duration * 100)))
    stamps -= stamps[0]
    s = stamps / stamps[-1]  # phase in [0, 1]
    bulge = rng.uniform(0.4, 1.0)
    x = (1.0 + 0.05 * rng.normal()) * (3 * s**2 - 2 * s**3)
    y = bulge * np.sin(np.pi * s) + 0.2 * s + 0.01 * rng.normal(size=s.size)
    trajectories.append(np.stack([x, y], -1))
    times.append(stamps)
print("samples per demo:", [len(t) for t in times])
print("durations (s):", np.round([t[-1] for t in times], 2))

folder = tempfile.mkdtemp()
dm.save_csv_folder(folder, dm.Demonstrations(trajectories, times, ["hand.0", "hand.1"]))
demos = dm.load_csv_folder(folder)  # blocks from the column names: {'hand': 2}
print("blocks:", demos.blocks, "files:", demos.names[:3], "...")

# %% [markdown]
# ## Fit as recorded
#
# Each demo's time stamps are normalised to a phase in `[0, 1]`; the basis is evaluated at those
# phases, so no resampling is needed. The demos' mean duration is kept (`model.duration_`) and
# makes velocities come out in metres per second.

# %%
basis = tp.RBFBasis(n_basis=12, n_steps=200)
model = tp.BayesianProMP(basis, blocks=demos.blocks, n_components="bic", covariance_prior=1e-4)
model.fit(demos.trajectories, times=demos.times)
print("components chosen:", model.n_components_, " mean duration (s):", round(model.duration_, 3))

# %% [markdown]
# ## Via points in one call
#
# Start exactly at the origin, pass `(0.5, 0.9)` m at 1.0 s, end at `(1.0, 0.2)` m. Exact via
# points hold with probability one: the conditioned weights live on an affine subspace, which the
# returned `TrajectoryDistribution` represents without adding noise.

# %%
via = [
    tp.ViaPoint("hand", [0.0, 0.0], phase=0.0),
    tp.ViaPoint("hand", [0.5, 0.9], time=1.0),
    tp.ViaPoint("hand", [1.0, 0.2], phase=1.0),
]
conditioned = model.condition_on_via_points(via)

phase = torch.linspace(0, 1, 200, dtype=torch.float64)
seconds = phase.numpy() * model.duration_
prior = {r: model.trajectory_moments(phase, derivative=r) for r in (0, 1)}
post = {r: conditioned.moments(phase, derivative=r, duration=model.duration_) for r in (0, 1)}
at_via = conditioned.moments(torch.tensor([1.0 / model.duration_], dtype=torch.float64)).mean
print("conditioned mean at 1.0 s:", at_via.numpy().round(6), " finite:", bool(post[0].finite))

# %% [markdown]
# A check of the analytic velocity against finite differences of the mean position:

# %%
h = 1e-4
mid = torch.tensor([0.3, 0.6], dtype=torch.float64)
fd = (conditioned.mean_trajectory(mid + h) - conditioned.mean_trajectory(mid - h)) / (
    2 * h * model.duration_)
analytic = conditioned.mean_trajectory(mid, derivative=1, duration=model.duration_)
print("max |analytic - finite difference| velocity (m/s):", float((analytic - fd).abs().max()))

# %% [markdown]
# ## Mean ± 2σ of position and velocity

# %%
fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
labels = ["x", "y"]
for r, unit, row in ((0, "m", 0), (1, "m/s", 1)):
    for j in range(2):
        ax = axes[row, j]
        for name, mom, colour in (("demonstrations' model", prior[r], "tab:blue"),
                                  ("conditioned on via points", post[r], "tab:red")):
            mean, sd = mom.mean[:, j].numpy(), mom.std[:, j].numpy()
            ax.plot(seconds, mean, color=colour, label=f"{name}: mean")
            ax.fill_between(seconds, mean - 2 * sd, mean + 2 * sd, color=colour, alpha=0.2,
                            label=f"{name}: ±2σ")
        if r == 0:
            for k, (traj, t) in enumerate(zip(demos.trajectories, demos.times)):
                ax.plot(t / t[-1] * model.duration_, traj[:, j], color="grey", lw=0.6, alpha=0.6,
                        label="demonstrations (time-normalised)" if k == 0 else None)
            for vp_t, vp_y in ((0.0, via[0].value), (1.0, via[1].value),
                               (model.duration_, via[2].value)):
                ax.plot(vp_t, vp_y[j], "k*", ms=11, label="via points" if vp_t == 0.0 else None)
        ax.set_title(f"{'position' if r == 0 else 'velocity'} of hand {labels[j]}")
        ax.set_ylabel(f"{labels[j]}{'' if r == 0 else ' velocity'} ({unit})")
        if row == 1:
            ax.set_xlabel("time (s), at the mean duration")
axes[0, 0].legend(fontsize=7, loc="upper left")
axes[1, 0].legend(fontsize=7, loc="upper left")
fig.suptitle("ProMP of recorded demonstrations: mean ± 2σ, before and after three via points")
fig.tight_layout()
plt.show()
