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
# # 02 — Epistemic vs aleatoric uncertainty
#
# The posterior predictive of a Bayesian GMM is a mixture of Student-t distributions. Conditioning
# component $k$ on an input $x$ gives the scale
#
# $$S^{o|i}_k = \underbrace{\frac{\nu_k}{\nu_k+d_i} C_k}_{S_{al}} + \underbrace{\frac{\delta_k(x)}{\nu_k+d_i} C_k}_{S_{ep}},
# \qquad \delta_k(x) = (x-m_k^i)^\top S_k^{ii^{-1}}(x-m_k^i),$$
#
# so the **aleatoric** part (the spread of the data around the component) does not depend on
# the query, while the **epistemic** part grows with the Mahalanobis distance $\delta_k(x)$ of the
# query from the data the component has seen. The active-learning criteria of torchpromp maximise
# the entropy of the epistemic part; this notebook shows what that quantity looks like.

# %%
# %matplotlib inline
import matplotlib.pyplot as plt
import torch

import torchpromp as tp

torch.manual_seed(0)
gen = torch.Generator().manual_seed(0)

# %% [markdown]
# ## Data: a 1-D input, a 2-D output, two clusters
#
# Points $(x, y_1, y_2)$ in two clusters along $x$; $y$ depends linearly on $x$ with noise.

# %%
def cluster(n, centre, slope, noise):
    x = centre + 0.6 * torch.randn(n, generator=gen, dtype=torch.float64)
    y1 = slope * x + noise * torch.randn(n, generator=gen, dtype=torch.float64)
    y2 = -0.5 * x + 1.0 + noise * torch.randn(n, generator=gen, dtype=torch.float64)
    return torch.stack([x, y1, y2], -1)


data = torch.cat([cluster(40, -2.0, 1.0, 0.3), cluster(40, 2.0, -1.0, 0.6)])   # (80, 3)
bgmm = tp.BayesianGMM(n_components=2, random_state=0).fit(data)
mix = bgmm.predictive()                     # StudentTMixture over (x, y1, y2)
print(mix, "\nweights:", mix.weights.numpy().round(3), " df:", mix.df.numpy().round(1))

# %% [markdown]
# ## Conditioning on a grid of inputs
#
# `mix.condition(idx, x, part=...)` conditions on the dimensions `idx` for a whole batch of inputs
# `x: (n, len(idx))` in one call. For each part we report the standard deviation of $y_1$
# *within* components, $\sqrt{\sum_k \pi_k^{o|i}(x)\,\mathrm{Var}_k[y_1]}$ (the spread of the
# component means is a third, separate source of spread and is left out).

# %%
xs = torch.linspace(-7, 7, 281, dtype=torch.float64)[:, None]          # (281, 1)


def within_std(conditional):
    var = conditional.covariance_matrix.diagonal(dim1=-2, dim2=-1)     # (n, K, d_o)
    return (conditional.weights[..., None] * var).sum(-2).sqrt()       # (n, d_o)


full = mix.condition([0], xs)
aleatoric = mix.condition([0], xs, part="aleatoric")
epistemic = mix.condition([0], xs, part="epistemic")

fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
ax = axes[0]
ax.scatter(data[:, 0], data[:, 1], s=8, color="0.4", label="data")
mean = full.mean[:, 0]
ax.plot(xs[:, 0], mean, "k", label="conditional mean of $y_1$")
ax.fill_between(xs[:, 0], mean - 2 * within_std(full)[:, 0], mean + 2 * within_std(full)[:, 0],
                color="C0", alpha=0.2, label="±2 std (full)")
ax.set_xlabel("x")
ax.set_ylabel("$y_1$")
ax.set_ylim(-8, 8)
ax.legend(fontsize=8)
ax = axes[1]
ax.plot(xs[:, 0], within_std(aleatoric)[:, 0], label="aleatoric std")
ax.plot(xs[:, 0], within_std(epistemic)[:, 0], label="epistemic std")
ax.plot(xs[:, 0], within_std(full)[:, 0], "k--", lw=1, label="full")
ax.hist(data[:, 0], bins=30, density=True, color="0.85", label="data density of x")
ax.set_xlabel("x")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# The aleatoric standard deviation does not depend on how far $x$ is from the data: it is constant
# wherever one cluster explains $x$ (higher for the noisier right-hand cluster; the BGMM's prior
# and the Student-t tails make it larger than the raw noise) and switches where the clusters meet;
# the epistemic one is near zero in the middle of each cluster and grows linearly with the
# distance from the data. (Since variances add, full² = aleatoric² + epistemic² within a
# component.)

# %%
gap = (within_std(full) ** 2 - within_std(aleatoric) ** 2 - within_std(epistemic) ** 2).abs().max()
print("max |full² - aleatoric² - epistemic²| =", float(gap))

# %% [markdown]
# ## Entropy of the epistemic part, and its bounds
#
# The acquisition of Alg 1 is the Kolchinsky–Tracey **lower bound** of the entropy of the epistemic
# part after moment matching it to a Gaussian mixture. `tp.entropy.epistemic_lower_bound` is the
# fast batched path (no per-query factorisation); the reference path is
# `lower_bound(mix.condition(..., part="epistemic").moment_match())`. We also compute the KL
# **upper bound** and a **Monte-Carlo** estimate of the same Gaussian mixture's entropy, on a
# coarser grid.

# %%
fast = tp.entropy.epistemic_lower_bound(mix, [0], xs)                    # (281,)
gmm = epistemic.moment_match()                                           # GaussianMixture, batch (281,)
lower = tp.entropy.lower_bound(gmm)
upper = tp.entropy.upper_bound(gmm)
print("fast path vs reference: max |diff| =", float((fast - lower).abs().max()))

coarse = slice(None, None, 14)
coarse_gmm = mix.condition([0], xs[coarse], part="epistemic").moment_match()
mc, se = tp.entropy.monte_carlo(coarse_gmm, 4000, generator=gen, return_std_error=True)

plt.figure(figsize=(7, 3.5))
plt.plot(xs[:, 0], fast, label="lower bound (Bhattacharyya), fast path")
plt.plot(xs[:, 0], upper, label="upper bound (KL)")
plt.errorbar(xs[coarse, 0], mc, yerr=3 * se, fmt="k.", label="Monte Carlo ±3 s.e.")
for centre in (-2, 2):
    plt.axvline(centre, color="0.8", zorder=0)
plt.xlabel("x")
plt.ylabel("entropy of the epistemic part (nats)")
plt.legend(fontsize=8)
plt.show()

ok = (lower[coarse] <= mc + 3 * se) & (mc - 3 * se <= upper[coarse])
print(f"lower <= MC <= upper (within 3 s.e.) at {int(ok.sum())} of {ok.numel()} inputs")
widest = int((upper - lower).argmax())
print(f"largest gap upper - lower = {float(upper[widest] - lower[widest]):.3f} nats at x = {float(xs[widest]):.2f}")

# %% [markdown]
# The bound is lowest at the cluster centres (where $\delta \to 0$; torchpromp floors $\delta$ at
# `tp.distributions.DELTA_FLOOR` so the log-determinant stays finite) and rises away from the
# data: maximising it asks for data where the model knows least. The two bounds can differ only
# where the components overlap (between the clusters); where one component dominates they
# coincide with each other and with the Monte-Carlo estimate.
#
# ## A 2-D input
#
# The same call takes 2-D inputs: condition on $(x_1, x_2)$ and evaluate the epistemic lower bound
# on a grid. Its gradient with respect to the input comes from autograd, which is what the
# gradient-based acquisition optimiser uses.

# %%
def blob(n, centre):
    x = torch.tensor(centre, dtype=torch.float64) + 0.5 * torch.randn(n, 2, generator=gen, dtype=torch.float64)
    y = x[:, :1] - x[:, 1:] + 0.2 * torch.randn(n, 1, generator=gen, dtype=torch.float64)
    return torch.cat([x, y], -1)


data2 = torch.cat([blob(30, (-1.5, 0.0)), blob(30, (1.5, 1.0))])          # (60, 3)
mix2 = tp.BayesianGMM(n_components=2, random_state=0).fit(data2).predictive()
bound = tp.entropy.EpistemicLowerBound(mix2, [0, 1])                     # set up once, query many times
g1, g2 = torch.meshgrid(torch.linspace(-4, 4, 81, dtype=torch.float64),
                        torch.linspace(-3, 4, 71, dtype=torch.float64), indexing="xy")
grid = torch.stack([g1, g2], -1)                                         # (71, 81, 2)
values = bound(grid)                                                     # (71, 81)

x0 = torch.tensor([[0.0, 0.5]], dtype=torch.float64, requires_grad=True)
bound(x0).sum().backward()
print("gradient of the bound at (0, 0.5):", x0.grad.numpy().round(3))

plt.figure(figsize=(6, 4.5))
plt.contourf(g1, g2, values, levels=30, cmap="viridis")
plt.colorbar(label="epistemic entropy lower bound (nats)")
plt.scatter(data2[:, 0], data2[:, 1], s=8, color="w", edgecolor="k", lw=0.3)
plt.xlabel("$x_1$")
plt.ylabel("$x_2$")
plt.title("the bound grows away from the data")
plt.show()

# %% [markdown]
# ## Choosing the number of components with scikit-learn
#
# `BayesianGMM` is a scikit-learn estimator, so `GridSearchCV` can pick `n_components` by the
# cross-validated `score` (the mean variational log-likelihood bound per point, as for sklearn's
# mixtures). Numpy input gives numpy results; the two blobs above call for two components.

# %%
from sklearn.model_selection import GridSearchCV

search = GridSearchCV(tp.BayesianGMM(random_state=0), {"n_components": [1, 2, 3, 4]}, cv=5)
search.fit(data2.numpy())
for k, s in zip(search.cv_results_["param_n_components"], search.cv_results_["mean_test_score"]):
    print(f"n_components = {k}: mean held-out score {s:.3f}")
print("chosen:", search.best_params_)
