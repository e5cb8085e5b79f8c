"""torch.distributions' contract, checked generically over every distribution class in
``torchpromp.distributions``: shapes, expand, sampling, moments and entropy against Monte Carlo,
reparametrised gradients against finite differences / closed forms, validation, devices.

Classes are discovered from the package; each needs a small example in ``EXAMPLES`` (a test fails
when one is missing), after which it gets every check here."""

from __future__ import annotations

import copy
import inspect
import math

import mpmath as mp
import pytest
import torch
from torch.distributions import Distribution, constraints

import torchpromp.distributions as tpd
from torchpromp import entropy as E
from torchpromp.distributions import GaussianMixture, MultivariateStudentT, StudentTMixture

F64 = torch.float64


def _spd_tril(gen, *shape, d):
    A = torch.randn(*shape, d, d, generator=gen, dtype=F64)
    return torch.linalg.cholesky(A @ A.mT / d + 0.5 * torch.eye(d, dtype=F64))


def _mvt(batch):
    gen = torch.Generator().manual_seed(1)
    df = torch.tensor([7.0, 30.0], dtype=F64)[: max(1, math.prod(batch))].reshape(batch)
    return MultivariateStudentT(
        df, torch.randn(*batch, 3, generator=gen, dtype=F64), _spd_tril(gen, *batch, d=3)
    )


def _t_mixture(batch):
    gen = torch.Generator().manual_seed(2)
    weights = torch.softmax(torch.randn(*batch, 2, generator=gen, dtype=F64), -1)
    df = torch.tensor([6.5, 12.0], dtype=F64).expand(*batch, 2)
    return StudentTMixture(
        weights,
        df,
        1.5 * torch.randn(*batch, 2, 2, generator=gen, dtype=F64),
        _spd_tril(gen, *batch, 2, d=2),
    )


def _g_mixture(batch):
    gen = torch.Generator().manual_seed(3)
    weights = torch.softmax(torch.randn(*batch, 3, generator=gen, dtype=F64), -1)
    return GaussianMixture(
        weights,
        torch.randn(*batch, 3, 2, generator=gen, dtype=F64),
        scale_tril=_spd_tril(gen, *batch, 3, d=2),
    )


#: one factory per distribution class: batch shape -> instance (df > 4 so MC moments converge)
EXAMPLES = {MultivariateStudentT: _mvt, StudentTMixture: _t_mixture, GaussianMixture: _g_mixture}


def _conditioned(family):
    """A mixture of ``family`` on 3 dims conditioned on dim 1 at one query per batch element:
    the factored (shared Schur factor × per-query scalar) form conditionals are stored in."""

    def make(batch):
        gen = torch.Generator().manual_seed(4)
        weights = torch.tensor([0.4, 0.6], dtype=F64)
        loc = torch.randn(2, 3, generator=gen, dtype=F64)
        tril = _spd_tril(gen, 2, d=3)
        if family is StudentTMixture:
            joint = StudentTMixture(weights, torch.tensor([5.0, 8.0], dtype=F64), loc, tril)
        else:
            joint = GaussianMixture(weights, loc, scale_tril=tril)
        x = torch.tensor([[0.3], [-0.8]], dtype=F64)[: max(1, math.prod(batch))].reshape(*batch, 1)
        return joint.condition([1], x)

    return make


#: further instances of the same classes in other internal representations
VARIANTS = {
    "StudentTMixture-conditioned": _conditioned(StudentTMixture),
    "GaussianMixture-conditioned": _conditioned(GaussianMixture),
}


def discovered_classes():
    return sorted(
        {
            obj
            for obj in vars(tpd).values()
            if inspect.isclass(obj)
            and issubclass(obj, Distribution)
            and obj.__module__.startswith("torchpromp")
        },
        key=lambda c: c.__name__,
    )


CLASSES = discovered_classes()
BATCHES = [(), (2,)]


@pytest.fixture
def restore_default_validation():
    before = Distribution._validate_args
    yield
    Distribution.set_default_validate_args(before)


def test_every_distribution_class_has_an_example():
    assert {MultivariateStudentT, StudentTMixture, GaussianMixture} <= set(CLASSES)
    missing = [c.__name__ for c in CLASSES if c not in EXAMPLES]
    assert not missing, f"add an example factory to EXAMPLES for {missing}"


CASES = {
    **{f"{c.__name__}-{b}": (EXAMPLES[c], b) for c in CLASSES if c in EXAMPLES for b in BATCHES},
    **{f"{name}-{b}": (make, b) for name, make in VARIANTS.items() for b in BATCHES},
}


@pytest.fixture(params=list(CASES))
def dist(request):
    make, batch = CASES[request.param]
    return make(batch)


# ------------------------------------------------------------------ declarations and shapes
def test_constraints_declared_and_met(dist):
    assert isinstance(dist.support, constraints.Constraint)
    assert dist.arg_constraints, "arg_constraints must be declared"
    for name, constraint in dist.arg_constraints.items():
        value = getattr(dist, name)
        assert isinstance(constraint, constraints.Constraint)
        checked = constraint.check(value)
        assert bool(checked.all()), name
        # the constraint's event covers everything but the batch (for a mixture: the component
        # axis too), as torch.distributions declares it
        assert checked.shape == dist.batch_shape, (name, tuple(checked.shape))
    assert dist._validate_args is True  # torch's global default


@pytest.mark.parametrize("sample_shape", [(), (5,), (2, 3), (0,)])
def test_sample_and_log_prob_shapes(dist, sample_shape):
    x = dist.sample(sample_shape, generator=torch.Generator().manual_seed(0))
    assert x.shape == (*sample_shape, *dist.batch_shape, *dist.event_shape)
    assert dist.log_prob(x).shape == (*sample_shape, *dist.batch_shape)
    if dist.has_rsample:
        assert dist.rsample(sample_shape).shape == x.shape


@pytest.mark.parametrize("bad", [(-1,), (2, -3), (1.5,), "ab"])
def test_bad_sample_shape_rejected(dist, bad):
    with pytest.raises(ValueError, match="sample_shape"):
        dist.sample(bad)


def test_expand_keeps_subclass_validation_and_density(dist):
    class Sub(type(dist)):
        pass

    sub = copy.copy(dist)
    sub.__class__ = Sub
    sub._validate_args = False
    new_batch = (4, *dist.batch_shape)
    expanded = sub.expand(new_batch)
    assert type(expanded) is Sub and expanded._validate_args is False
    assert expanded.batch_shape == new_batch and expanded.event_shape == dist.event_shape
    x = dist.sample((3,), generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(
        expanded.log_prob(x.unsqueeze(1)), dist.log_prob(x).unsqueeze(1).expand(3, *new_batch)
    )
    assert dist.expand(new_batch)._validate_args is True


# ------------------------------------------------------------------ values and validation
def test_nan_value_rejected_when_validating(dist, restore_default_validation):
    x = dist.sample()
    x[..., 0] = math.nan
    with pytest.raises(ValueError, match="support"):
        dist.log_prob(x)
    Distribution.set_default_validate_args(False)
    quiet = EXAMPLES[type(dist)](tuple(dist.batch_shape))
    assert quiet._validate_args is False
    assert torch.isnan(quiet.log_prob(x)).all()
    Distribution.set_default_validate_args(True)
    assert EXAMPLES[type(dist)](tuple(dist.batch_shape))._validate_args is True


def test_infinite_values_have_log_density_minus_inf(dist):
    x = dist.sample((3,), generator=torch.Generator().manual_seed(2))
    x[0, ..., 0] = math.inf
    x[1, ..., -1] = -math.inf
    lp = dist.log_prob(x)
    assert (lp[:2] == -math.inf).all() and torch.isfinite(lp[2]).all()


def test_huge_finite_values_never_nan(dist):
    x = torch.full((*dist.batch_shape, dist.event_shape[0]), 1e200, dtype=F64)
    lp = dist.log_prob(x)
    assert not torch.isnan(lp).any()
    if isinstance(dist, (MultivariateStudentT, StudentTMixture)):
        assert torch.isfinite(lp).all()  # polynomial tails: finite far beyond sqrt(float max)


def test_value_shape_errors_are_value_errors(dist):
    d = dist.event_shape[0]
    with pytest.raises(ValueError, match="trailing dimension"):
        dist.log_prob(torch.zeros(*dist.batch_shape, d + 1, dtype=F64))
    if dist.batch_shape:
        with pytest.raises(ValueError, match="broadcast"):
            dist.log_prob(torch.zeros(5, d, dtype=F64))


# ------------------------------------------------------------------ Monte Carlo
def test_mean_variance_entropy_against_monte_carlo(dist):
    n = 40000
    x = dist.sample((n,), generator=torch.Generator().manual_seed(3))
    se_mean = x.std(0) / math.sqrt(n)
    assert ((x.mean(0) - dist.mean).abs() <= 5 * se_mean).all()
    centred2 = (x - dist.mean).square()
    se_var = centred2.std(0) / math.sqrt(n)
    assert ((centred2.mean(0) - dist.variance).abs() <= 6 * se_var).all()
    cov = (
        dist.covariance_matrix
        if isinstance(dist, MultivariateStudentT)
        else dist.mixture_covariance
    )
    outer = (x - dist.mean).unsqueeze(-1) * (x - dist.mean).unsqueeze(-2)
    assert ((outer.mean(0) - cov).abs() <= 6 * outer.std(0) / math.sqrt(n)).all()
    try:
        entropy = dist.entropy()
    except NotImplementedError:  # mixtures: no closed form; bounds are tested in test_entropy
        return
    log_p = dist.log_prob(x)
    assert ((-log_p.mean(0) - entropy).abs() <= 5 * log_p.std(0) / math.sqrt(n)).all()


def test_rsample_gradients(dist):
    if not dist.has_rsample:
        with pytest.raises(NotImplementedError):
            dist.rsample()
        return
    params = {name: getattr(dist, name).detach().clone() for name in ("loc", "scale_tril")}

    def draw(**overrides):
        p = {**params, **overrides}
        return type(dist)(dist.df, p["loc"], p["scale_tril"]).rsample(
            (4,), generator=torch.Generator().manual_seed(5)
        )

    # loc and scale_tril: the draw is a smooth function of them at fixed noise -> finite differences
    weights = torch.randn(
        4, *dist.batch_shape, 3, generator=torch.Generator().manual_seed(6), dtype=F64
    )
    for name, value in params.items():
        leaf = value.clone().requires_grad_(True)
        (grad,) = torch.autograd.grad((draw(**{name: leaf}) * weights).sum(), leaf)
        h = 1e-6
        for index in [(0,) * value.dim(), tuple(s - 1 for s in value.shape)]:
            step = torch.zeros_like(value)
            step[index] = h
            plus, minus = (draw(**{name: value + sgn * step}) for sgn in (1, -1))
            fd = ((plus - minus) * weights).sum() / (2 * h)
            assert abs(float(grad[index]) - float(fd)) < 1e-6 * max(1.0, abs(float(fd)))
    # df: implicit reparametrisation; d/dν E[(x−loc)²] against the closed form −2/(ν−2)² S_jj
    df = dist.df.detach().clone().requires_grad_(True)
    t = type(dist)(df, params["loc"], params["scale_tril"])
    x = t.rsample((200000,), generator=torch.Generator().manual_seed(7))
    (grad,) = torch.autograd.grad((x - params["loc"]).square()[..., 0].mean(0).sum(), df)
    scale00 = (params["scale_tril"] @ params["scale_tril"].mT)[..., 0, 0]
    expected = -2.0 / (df.detach() - 2) ** 2 * scale00
    assert torch.allclose(grad, expected, rtol=0.15)


# ------------------------------------------------------------------ df-specific contract
T_CLASSES = [c for c in CLASSES if "df" in c.arg_constraints]


@pytest.mark.parametrize("cls", T_CLASSES, ids=lambda c: c.__name__)
def test_covariance_with_small_df_is_inf_everywhere(cls):
    base = EXAMPLES[cls](())
    df = torch.full_like(base.df, 1.5)
    dist = (
        cls(df, base.loc, base.scale_tril)
        if cls is MultivariateStudentT
        else cls(base.weights, df, base.loc, base.scale_tril)
    )
    cov = dist.covariance_matrix
    assert not torch.isnan(cov).any() and (cov == math.inf).all()
    assert (dist.variance == math.inf).all()


@pytest.mark.parametrize("cls", T_CLASSES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("bad", [math.inf, 0.0, -1.0, math.nan])
def test_bad_df_rejected(cls, bad):
    base = EXAMPLES[cls](())
    df = torch.full_like(base.df, bad)
    with pytest.raises(ValueError, match="df"):
        if cls is MultivariateStudentT:
            cls(df, base.loc, base.scale_tril)
        else:
            cls(base.weights, df, base.loc, base.scale_tril)


DFS = [
    1e-2,
    0.3,
    1.0,
    2.5,
    9.999,
    10.0,
    20.0,
    150.0,
    1e4,
    1e8,
    1e10,
    1e12,
    1e16,
    1e20,
    1e50,
    1e100,
    1e200,
    1e300,
]


def _mp_log_density(df, delta, d, half_logdet):
    nu, a = mp.mpf(df), mp.mpf(d) / 2
    return (
        mp.loggamma(nu / 2 + a)
        - mp.loggamma(nu / 2)
        - a * mp.log(nu * mp.pi)
        - half_logdet
        - (nu / 2 + a) * mp.log1p(delta / nu)
    )


@pytest.mark.parametrize("d", [1, 4])
@pytest.mark.parametrize("df", DFS)
def test_student_t_exact_from_tiny_to_huge_df(d, df):
    mp.mp.dps = 40 + int(max(0.0, math.log10(df)))
    gen = torch.Generator().manual_seed(d)
    tril = _spd_tril(gen, d=d)
    loc = torch.randn(d, generator=gen, dtype=F64)
    x = loc + torch.tensor([[0.0] * d, [0.3] * d, [7.0] * d], dtype=F64)
    L = mp.matrix(tril.tolist())
    half_logdet = sum(mp.log(L[i, i]) for i in range(d))
    t = MultivariateStudentT(df, loc, tril)
    mix = StudentTMixture(
        torch.ones(1, dtype=F64), torch.tensor([df], dtype=F64), loc[None], tril[None]
    )
    for row, lp, lp_mix in zip(x, t.log_prob(x), mix.log_prob(x)):
        r = mp.lu_solve(L, mp.matrix((row - loc).tolist()))
        delta = sum(v**2 for v in r)
        ref = _mp_log_density(df, delta, d, half_logdet)
        for value in (lp, lp_mix):
            assert abs(float(value) - float(ref)) <= 1e-12 * max(1.0, abs(float(ref))), (value, ref)
    nu, a = mp.mpf(df), mp.mpf(d) / 2
    ref = (
        -mp.loggamma(nu / 2 + a)
        + mp.loggamma(nu / 2)
        + a * mp.log(nu * mp.pi)
        + half_logdet
        + (nu / 2 + a) * (mp.digamma(nu / 2 + a) - mp.digamma(nu / 2))
    )
    assert abs(float(t.entropy()) - float(ref)) <= 1e-12 * max(1.0, abs(float(ref)))


def test_student_t_tends_to_the_gaussian():
    gen = torch.Generator().manual_seed(9)
    tril, loc = _spd_tril(gen, d=3), torch.randn(3, generator=gen, dtype=F64)
    gauss = torch.distributions.MultivariateNormal(loc, scale_tril=tril)
    x = torch.randn(5, 3, generator=gen, dtype=F64)
    t = MultivariateStudentT(1e300, loc, tril)
    torch.testing.assert_close(t.log_prob(x), gauss.log_prob(x), rtol=1e-14, atol=1e-14)
    torch.testing.assert_close(t.entropy(), gauss.entropy(), rtol=1e-14, atol=1e-14)


# ------------------------------------------------------------------ conditioning and bounds
COND_CLASSES = [c for c in CLASSES if hasattr(c, "condition")]


@pytest.mark.parametrize("cls", COND_CLASSES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("eps", [-1.0, 0.0, math.nan, math.inf, "1e-3"])
def test_condition_rejects_bad_eps(cls, eps):
    dist = EXAMPLES[cls](())
    with pytest.raises(ValueError, match="eps"):
        dist.condition([0], torch.zeros(1, 1, dtype=F64), eps=eps)


@pytest.mark.parametrize("cls", COND_CLASSES, ids=lambda c: c.__name__)
def test_derived_distributions_keep_validation(cls):
    dist = EXAMPLES[cls](())
    dist._validate_args = False
    derived = [
        dist.marginal([1]),
        dist.condition([0], torch.zeros(1, 1, dtype=F64)),
        dist.affine(torch.eye(2, dtype=F64)),
        dist.to(torch.float32),
    ]
    assert all(type(c) is cls and c._validate_args is False for c in derived)


def test_bounds_reject_student_t_mixtures():
    mix = _t_mixture(())
    for bound in (E.lower_bound, E.upper_bound):
        with pytest.raises(TypeError, match="moment_match"):
            bound(mix)
    component = torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(mix.weights), mix.component_distribution
    )
    with pytest.raises(TypeError, match="moment_match"):
        E.upper_bound(component)


def _as_torch_mixture(gmm):
    return torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(logits=gmm.log_weights),
        torch.distributions.MultivariateNormal(gmm.loc, scale_tril=gmm.scale_tril),
    )


@pytest.mark.parametrize("df", [2.2, 3.0, 10.0, 1000.0])
@pytest.mark.parametrize("kind", ["GaussianMixture", "MixtureSameFamily"])
def test_bounds_bracket_monte_carlo_across_df(df, kind):
    """The bounds of the moment-matched mixture (what the acquisitions use) are on the right side
    of its Monte-Carlo entropy, for every input type the functions accept."""
    gen = torch.Generator().manual_seed(int(df))
    weights = torch.tensor([0.2, 0.5, 0.3], dtype=F64)
    loc = 0.8 * torch.randn(3, 2, generator=gen, dtype=F64)
    mix = StudentTMixture(weights, torch.full((3,), df, dtype=F64), loc, _spd_tril(gen, 3, d=2))
    gmm = mix.moment_match()
    target = gmm if kind == "GaussianMixture" else _as_torch_mixture(gmm)
    mc, se = E.monte_carlo(target, 40000, torch.Generator().manual_seed(1), return_std_error=True)
    assert float(E.lower_bound(target)) <= float(mc + 4 * se)
    assert float(mc - 4 * se) <= float(E.upper_bound(target))


# ------------------------------------------------------------------ devices
def test_to_dtype_keeps_class_and_density(dist):
    single = dist.to(torch.float32)
    assert type(single) is type(dist) and single.loc.dtype == torch.float32
    assert single.batch_shape == dist.batch_shape
    x = dist.sample((4,), generator=torch.Generator().manual_seed(8))
    torch.testing.assert_close(
        single.log_prob(x.float()).double(), dist.log_prob(x), rtol=1e-4, atol=1e-4
    )
    assert dist.to(dtype=F64, device="cpu").loc.device.type == "cpu"
    with pytest.raises(ValueError, match="floating"):
        dist.to(torch.int64)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error raised without CUDA")
def test_to_cuda_without_cuda_is_a_clear_error(dist):
    with pytest.raises(ValueError, match="CUDA is not available"):
        dist.to("cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_on_cuda_matches_cpu(dist):
    gpu = dist.to("cuda")
    x = dist.sample((16,), generator=torch.Generator().manual_seed(9))
    torch.testing.assert_close(
        gpu.log_prob(x.cuda()).cpu(), dist.log_prob(x), rtol=1e-10, atol=1e-10
    )
    assert gpu.sample((8,)).device.type == "cuda"
    if hasattr(gpu, "condition"):
        xi = torch.zeros(5, 1, dtype=F64)
        cond, ref = gpu.condition([0], xi.cuda()), dist.condition([0], xi)
        torch.testing.assert_close(cond.loc.cpu(), ref.loc, rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(cond.scale_tril.cpu(), ref.scale_tril, rtol=1e-10, atol=1e-10)


def test_constructor_shape_errors_are_value_errors():
    eye = torch.eye(2, dtype=F64)
    with pytest.raises(ValueError, match="broadcast"):
        MultivariateStudentT(torch.ones(3, dtype=F64) * 5, torch.zeros(2, 2, dtype=F64), eye)
    with pytest.raises(ValueError, match="scale_tril"):
        MultivariateStudentT(5.0, torch.zeros(2, dtype=F64), torch.eye(3, dtype=F64))
    w = torch.full((3, 2), 0.5, dtype=F64)
    with pytest.raises(ValueError, match="broadcast"):
        StudentTMixture(
            w,
            torch.full((2,), 5.0, dtype=F64),
            torch.zeros(2, 2, 2, dtype=F64),
            eye.expand(2, 2, 2, 2),
        )
    with pytest.raises(ValueError, match="broadcast"):
        GaussianMixture(w, torch.zeros(2, 2, 2, dtype=F64), scale_tril=eye.expand(2, 2, 2, 2))
    with pytest.raises(TypeError, match="validate_args"):
        MultivariateStudentT(5.0, torch.zeros(2, dtype=F64), eye, validate_args="yes")
