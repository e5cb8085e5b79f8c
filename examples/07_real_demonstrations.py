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
# # 07 — Real recorded demonstrations
#
# Human handwriting motions from the LASA handwriting data set (Khansari-Zadeh & Billard, *IEEE
# T-RO* 2011): a pen's `x, y` in **millimetres**, drawn 7 times per shape on a Tablet-PC, each demo
# with its own time stamps and duration. A small subset ships with torchpromp
# (`tp.datasets.load_lasa`; source and licence in `torchpromp/data/lasa/README.md`).
#
# Everything below uses the library's defaults — `tp.RBFBasis()` and
# `tp.BayesianProMP(basis, blocks=...)` — fitted as recorded, beside
# [movement_primitives](https://github.com/dfki-ric/movement_primitives)' `ProMP` with the same
# number of basis functions per dimension (30) on the same data:
#
# 1. reconstruction of each demo from its weights;
# 2. held-out log-likelihood (leave one demo out);
# 3. conditioning on the held-out demo's start and end, in mm and in metres;
# 4. velocities from the time stamps against the recorded ones;
# 5. sets that mix movement styles, separated by the mixture's components.

# %%
# %matplotlib inline
import warnings

import matplotlib.pyplot as plt
import numpy as np
import torch
from movement_primitives.promp import ProMP
from scipy import stats
from sklearn.metrics import adjusted_rand_score

import torchpromp as tp
from torchpromp.basis import normalised_phases

torch.manual_seed(0)
warnings.filterwarnings("ignore", message=".*did not converge.*")  # variational fits on 6-7 demos

SHAPE = "CShape"
demos, velocities = tp.datasets.load_lasa(SHAPE, velocities=True)
print(f"{SHAPE}: {len(demos)} demos of shape {demos.trajectories[0].shape}, blocks {demos.blocks}")
print("durations (s):", np.round([t[-1] for t in demos.times], 2))

# %% [markdown]
# ## Fit as recorded, and reconstruct
#
# `fit(trajectories, times)` places each demo at its own phases (time stamps normalised by its
# start and end) and keeps the durations. `reconstruct` evaluates each demo's least-squares fit at
# its own samples; `residual_variance_` is its mean squared residual (mm²), the default
# observation noise of the likelihood below.

# %%
N_BASIS = 30  # the default of tp.RBFBasis()


def fit_tp(trajectories, times):
    return tp.BayesianProMP(tp.RBFBasis(), blocks=demos.blocks).fit(trajectories, times)


def fit_mp(trajectories, times):
    mp = ProMP(n_dims=2, n_weights_per_dim=N_BASIS)
    mp.imitate([t.copy() for t in times], trajectories)  # ProMP normalises times in place
    return mp


def mp_reconstruct(stamps, y, derivative=0):
    """movement_primitives' least-squares fit of one demo at its stamps; velocities per second."""
    mp = ProMP(n_dims=2, n_weights_per_dim=N_BASIS)
    w = mp.weights(stamps.copy(), y)  # copies: ProMP normalises time arrays in place
    if derivative:  # its derivative is per unit of normalised time
        return mp.from_weight_distribution(w, None).mean_velocities(stamps.copy()) / stamps[-1]
    return mp.trajectory_from_weights(stamps.copy(), w)


model = fit_tp(demos.trajectories, demos.times)
print("torchpromp components:", model.n_components_, " residual variance (mm²):",
      round(model.residual_variance_, 4))

recon = model.reconstruct(demos.trajectories, demos.times)
rmse_tp = [float(np.sqrt(((r.numpy() - y) ** 2).sum(-1).mean()))
           for r, y in zip(recon, demos.trajectories)]
rmse_mp = [float(np.sqrt(((mp_reconstruct(t, y) - y) ** 2).sum(-1).mean()))
           for y, t in zip(demos.trajectories, demos.times)]
print("reconstruction RMSE (mm), torchpromp:", np.round(rmse_tp, 3))
print("reconstruction RMSE (mm), movement_primitives:", np.round(rmse_mp, 3))

# %% [markdown]
# ## Leave one demo out: likelihood and start/end conditioning
#
# For each of the 7 folds both libraries are fitted to the other 6 demos. The held-out demo's
# **log-likelihood per time step** is `model.log_likelihood(held, times, per_step=True)`: the
# predictive Student-t mixture pushed through the basis at the demo's phases, plus the fit's
# residual variance on every sample. For `ProMP` the same density is assembled by hand: the
# Gaussian over its weights through its basis, plus its own fit's residual variance. That
# Gaussian's covariance is estimated from 6 demos, so away from the few directions they span only
# the (tiny) residual noise is left; the second line puts a common 1 mm² noise in both models.
#
# Conditioning: exact via points at the held-out demo's start (phase 0) and end (phase 1); the
# conditioned mean is compared with the held-out demo (RMSE, mm) and with the unconditioned mean.

# %%
def rmse(a, b):
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))


def mp_residual_variance(trajectories, times):
    res = [mp_reconstruct(t, y) - y for y, t in zip(trajectories, times)]
    return float(np.mean(np.concatenate(res) ** 2))


def leave_one_out(units):
    data = tp.datasets.load_lasa(SHAPE, units=units)
    to_mm = 1.0 if units == "mm" else 1000.0
    rows = []
    for i in range(len(data)):
        keep = [j for j in range(len(data)) if j != i]
        train = [data.trajectories[j] for j in keep], [data.times[j] for j in keep]
        held, stamps = data.trajectories[i], data.times[i]
        phase = normalised_phases(stamps)
        m = fit_tp(*train)
        cond = m.condition_on_via_points([tp.ViaPoint("pen", held[0], phase=0.0),
                                          tp.ViaPoint("pen", held[-1], phase=1.0)])
        row = {"tp_ll": float(m.log_likelihood([held], [stamps], per_step=True)[0]),
               "tp_ll_1": float(m.log_likelihood([held], [stamps], noise=1.0 * to_mm**-2,
                                                 per_step=True)[0]),
               "tp_cond": to_mm * rmse(cond.moments(phase).mean.numpy(), held),
               "tp_prior": to_mm * rmse(m.trajectory_moments(phase).mean.numpy(), held)}
        if units == "mm":
            p = fit_mp(*train)
            mean = p.mean_trajectory(stamps.copy()).T.ravel()  # dimension-major, as its covariance
            cov = p.cov_trajectory(stamps.copy())  # (2 T, 2 T)
            for key, var in (("mp_ll", mp_residual_variance(*train)), ("mp_ll_1", 1.0)):
                row[key] = stats.multivariate_normal(mean, cov + var * np.eye(len(mean))).logpdf(
                    held.T.ravel()) / len(held)
            c = p.condition_position(held[0], t=0.0).condition_position(held[-1], t=1.0)
            row["mp_cond"] = rmse(c.mean_trajectory(stamps.copy()), held)
            row["mp_prior"] = rmse(p.mean_trajectory(stamps.copy()), held)
        rows.append(row)
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


loo_mm = leave_one_out("mm")
print("held-out log-likelihood per time step (nats, data in mm)")
print("  torchpromp:         ", np.round(loo_mm["tp_ll"], 2), " mean", round(loo_mm["tp_ll"].mean(), 2))
print("  movement_primitives:", np.round(loo_mm["mp_ll"], 2), " mean", round(loo_mm["mp_ll"].mean(), 2))
print("  the same with an observation noise of 1 mm² for both: torchpromp",
      round(loo_mm["tp_ll_1"].mean(), 2), " movement_primitives", round(loo_mm["mp_ll_1"].mean(), 2))
print("start/end-conditioned RMSE (mm)")
print("  torchpromp:         ", np.round(loo_mm["tp_cond"], 2), " mean", round(loo_mm["tp_cond"].mean(), 2))
print("  movement_primitives:", np.round(loo_mm["mp_cond"], 2), " mean", round(loo_mm["mp_cond"].mean(), 2))
for lib in ("tp", "mp"):
    won = int((loo_mm[f"{lib}_cond"] < loo_mm[f"{lib}_prior"]).sum())
    print(f"  {lib}: conditioning beats the unconditioned mean in {won} of 7 folds")

# %% [markdown]
# The same folds with the demos in metres. A model whose defaults do not depend on the units gives
# the same conditioned trajectories (here converted back to mm) and the same folds won.

# %%
loo_m = leave_one_out("m")
won = {u: int((f["tp_cond"] < f["tp_prior"]).sum()) for u, f in (("mm", loo_mm), ("m", loo_m))}
rel = np.abs(loo_m["tp_cond"] / loo_mm["tp_cond"] - 1)
print("torchpromp conditioned RMSE (mm), fitted in metres:", np.round(loo_m["tp_cond"], 2))
print("folds won: in mm", won["mm"], "of 7, in metres", won["m"], "of 7;",
      f"largest relative difference of the conditioned RMSE: {100 * rel.max():.1f} %")

fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
x = np.arange(7)
ax[0].bar(x - 0.2, loo_mm["tp_ll_1"], 0.4, label="torchpromp")
ax[0].bar(x + 0.2, loo_mm["mp_ll_1"], 0.4, label="movement_primitives")
ax[0].set(xlabel="held-out demo", ylabel="log-likelihood per step (nats)",
          title="held-out density (mm), 1 mm² observation noise")
ax[0].legend(fontsize=8)
for key, label in (("tp_cond", "torchpromp, mm"), ("mp_cond", "movement_primitives, mm")):
    ax[1].plot(x, loo_mm[key], "o-", label=label)
ax[1].plot(x, loo_m["tp_cond"], "s--", label="torchpromp, fitted in m")
ax[1].plot(x, loo_mm["tp_prior"], "k:", label="torchpromp unconditioned mean")
ax[1].set(xlabel="held-out demo", ylabel="RMSE (mm)", title="conditioned on start and end")
ax[1].legend(fontsize=8)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Velocities from the time stamps
#
# With time stamps the derivatives are per second: `reconstruct(..., derivative=1)` is each
# demo's fitted velocity, in mm/s, against the velocity recorded with the data set.
# `sample_trajectories(n, times)` draws whole movements at a demo's own time stamps.

# %%
vel_tp = model.reconstruct(demos.trajectories, demos.times, derivative=1)
rel_tp, rel_mp = [], []
for v_hat, v, y, t in zip(vel_tp, velocities, demos.trajectories, demos.times):
    rel_tp.append(np.linalg.norm(v_hat.numpy() - v) / np.linalg.norm(v))
    v_mp = mp_reconstruct(t, y, derivative=1)
    rel_mp.append(np.linalg.norm(v_mp - v) / np.linalg.norm(v))
print("relative velocity RMSE, torchpromp:", round(float(np.mean(rel_tp)), 3),
      " movement_primitives:", round(float(np.mean(rel_mp)), 3))

draws = model.sample_trajectories(5, demos.times[0], generator=torch.Generator().manual_seed(0))
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
for k, y in enumerate(demos.trajectories):
    ax[0].plot(y[:, 0], y[:, 1], color="grey", lw=1, label="demonstrations" if k == 0 else None)
for k, d in enumerate(draws.numpy()):
    ax[0].plot(d[:, 0], d[:, 1], color="tab:blue", lw=0.8, alpha=0.8,
               label="samples at demo 0's times" if k == 0 else None)
ax[0].set(xlabel="x (mm)", ylabel="y (mm)", title=f"{SHAPE}: demos and model samples")
ax[0].legend(fontsize=8)
ax[1].plot(demos.times[0], velocities[0][:, 0], "k", lw=1.5, label="recorded")
ax[1].plot(demos.times[0], vel_tp[0][:, 0].numpy(), "tab:blue", label="torchpromp fit")
ax[1].set(xlabel="time (s)", ylabel="x velocity (mm/s)", title="demo 0: velocity")
ax[1].legend(fontsize=8)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Mixed movement styles
#
# Each `Multi_Models_*` set mixes 2 or 3 styles (distinct start points and paths; labels from
# `tp.datasets.lasa_styles`). The fitted mixture's most probable component per demo
# (`model.bgmm_.predict(model.weights_)`) is compared with the styles by the adjusted Rand index
# (1: the same partition). Shown for the default component rule and for `n_components="bic"`.

# %%
fig, axes = plt.subplots(1, 4, figsize=(14, 3.4))
for ax, name in zip(axes, [f"Multi_Models_{i}" for i in range(1, 5)]):
    data = tp.datasets.load_lasa(name)
    styles = tp.datasets.lasa_styles(name)
    scores = {}
    for rule in (None, "bic"):
        m = tp.BayesianProMP(tp.RBFBasis(), blocks=data.blocks, n_components=rule).fit(
            data.trajectories, data.times)
        labels = np.asarray(m.bgmm_.predict(m.weights_))
        scores["default" if rule is None else rule] = (adjusted_rand_score(styles, labels), labels)
    print(f"{name}: styles {styles.tolist()}; " + "; ".join(
        f"{k}: components {v[1].tolist()} (ARI {v[0]:.2f})" for k, v in scores.items()))
    for y, lab in zip(data.trajectories, scores["default"][1]):
        ax.plot(y[:, 0], y[:, 1], color=f"C{lab}")
    ax.set(title=f"{name}\ndefault ARI {scores['default'][0]:.2f}", xlabel="x (mm)")
axes[0].set_ylabel("y (mm)")
fig.suptitle("mixed-style sets, coloured by the default model's component")
fig.tight_layout()
plt.show()
