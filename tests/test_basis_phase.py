"""The basis at arbitrary phases, its derivatives, and fitting demonstrations as recorded."""

import numpy as np
import pytest
import torch

import torchpromp as tp
from torchpromp.promp import bic_n_components


def numpy_basis(phase, centers, width, T):
    """Independent reference: the normalised RBFs at continuous steps, in numpy."""
    t = np.asarray(phase)[:, None] * (T - 1)
    phi = np.exp(-((t - np.asarray(centers)[None, :]) ** 2) / (2 * width))
    return phi / phi.sum(-1, keepdims=True)


def test_step_grid_reproduces_the_basis_matrix():
    for T, M in ((100, 10), (639, 30)):
        basis = tp.RBFBasis(M, T)
        assert torch.equal(basis.evaluate_steps(torch.arange(T)), basis.matrix)
        phase = torch.arange(T, dtype=torch.float64) / (T - 1)
        torch.testing.assert_close(basis.evaluate(phase), basis.matrix, atol=1e-14, rtol=0)


def test_values_match_an_independent_numpy_basis():
    basis = tp.RBFBasis(12, 80)
    phase = np.random.default_rng(0).uniform(0, 1, 50)
    ref = numpy_basis(phase, basis.centers.numpy(), basis.width, 80)
    np.testing.assert_allclose(basis.evaluate(torch.tensor(phase)).numpy(), ref, atol=1e-14)


@pytest.mark.parametrize("duration", [None, 2.5])
def test_derivatives_match_autograd_and_finite_differences(duration):
    basis = tp.RBFBasis(10, 60)
    phase = torch.linspace(0.02, 0.98, 9, dtype=torch.float64)
    scale = 1.0 if duration is None else duration
    jac = torch.autograd.functional.jacobian(lambda s: basis.evaluate(s), phase)  # (n, M, n)
    d1_auto = torch.einsum("nmn->nm", jac) / scale

    def second(m):
        return torch.autograd.functional.hessian(lambda s: basis.evaluate(s)[0, m], phase[:1])[0, 0]

    hess = torch.stack([second(m) for m in range(10)])
    torch.testing.assert_close(basis.evaluate(phase, 1, duration), d1_auto, atol=1e-10, rtol=1e-10)
    torch.testing.assert_close(
        basis.evaluate(phase[:1], 2, duration)[0], hess / scale**2, atol=1e-8, rtol=1e-9
    )
    h = 1e-5
    fd1 = (basis.evaluate(phase + h) - basis.evaluate(phase - h)) / (2 * h) / scale
    fd2 = (
        (basis.evaluate(phase + h) - 2 * basis.evaluate(phase) + basis.evaluate(phase - h))
        / h**2
        / scale**2
    )
    assert (basis.evaluate(phase, 1, duration) - fd1).abs().max() < 1e-6 * fd1.abs().max()
    assert (basis.evaluate(phase, 2, duration) - fd2).abs().max() < 1e-4 * fd2.abs().max()
    # a normalised basis sums to one, so its derivatives sum to zero
    assert basis.evaluate(phase, 1).sum(-1).abs().max() < 1e-10
    assert basis.evaluate(phase, 2).sum(-1).abs().max() < 1e-7


def test_trajectory_velocity_and_acceleration_from_weights():
    basis = tp.RBFBasis(15, 200)
    w = torch.randn(3, 2 * 15, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    grid = torch.arange(200, dtype=torch.float64) / 199
    torch.testing.assert_close(
        basis.trajectory_at(w, grid), basis.trajectory(w), atol=1e-13, rtol=0
    )
    s = torch.linspace(0.1, 0.9, 7, dtype=torch.float64)
    h, dur = 1e-5, 4.0
    fd_v = (basis.trajectory_at(w, s + h) - basis.trajectory_at(w, s - h)) / (2 * h * dur)
    fd_a = (
        basis.trajectory_at(w, s + h)
        - 2 * basis.trajectory_at(w, s)
        + basis.trajectory_at(w, s - h)
    ) / (h * dur) ** 2
    torch.testing.assert_close(basis.trajectory_at(w, s, 1, dur), fd_v, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(basis.trajectory_at(w, s, 2, dur), fd_a, atol=1e-3, rtol=1e-4)
    assert basis.trajectory_at(w, s, 1, dur).shape == (3, 7, 2)


def test_bad_phase_derivative_duration():
    basis = tp.RBFBasis(5, 20)
    with pytest.raises(ValueError, match="phase must lie in"):
        basis.evaluate([1.2])
    with pytest.raises(ValueError, match="derivative must be"):
        basis.evaluate([0.5], 3)
    with pytest.raises(ValueError, match="duration"):
        basis.evaluate([0.5], 1, duration=-1.0)


def test_fit_demos_on_the_grid_equals_fit_and_matches_lstsq_off_grid():
    basis = tp.RBFBasis(8, 50, ridge=0.0)
    gen = torch.Generator().manual_seed(0)
    traj = torch.randn(3, 50, 2, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(basis.fit_demos(list(traj)), basis.fit(traj), atol=1e-10, rtol=0)
    # a recorded demo: 37 irregular stamps in seconds
    stamps = np.sort(np.random.default_rng(2).uniform(0.3, 2.1, 37))
    demo = np.random.default_rng(3).normal(size=(37, 2))
    w = basis.fit_demos([demo], [stamps])[0].numpy()
    phase = (stamps - stamps[0]) / (stamps[-1] - stamps[0])
    Phi = numpy_basis(phase, basis.centers.numpy(), basis.width, 50)
    for d in range(2):
        ref = np.linalg.lstsq(Phi, demo[:, d], rcond=None)[0]
        np.testing.assert_allclose(w[d * 8 : (d + 1) * 8], ref, atol=1e-8)
    # seconds or phases: the same weights
    torch.testing.assert_close(
        basis.fit_demos([demo], [phase])[0], torch.tensor(w), atol=1e-10, rtol=0
    )


def test_fit_demos_errors_name_the_demo():
    basis = tp.RBFBasis(5, 30)
    good = [np.zeros((20, 2)), np.ones((25, 2))]
    nan = np.ones((10, 2))
    nan[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"demos\[2\] contains 1 NaN"):
        basis.fit_demos(good + [nan])
    with pytest.raises(ValueError, match=r"demos\[1\] must have at least 2 samples"):
        basis.fit_demos([good[0], np.zeros((1, 2))])
    with pytest.raises(ValueError, match=r"demos\[1\] has 3 columns"):
        basis.fit_demos([good[0], np.zeros((20, 3))])
    with pytest.raises(ValueError, match=r"times\[1\] must be strictly increasing"):
        basis.fit_demos(good, [np.arange(20.0), np.r_[np.arange(24.0), 23.0]])
    with pytest.raises(ValueError, match=r"times\[0\] has 19 stamps"):
        basis.fit_demos(good, [np.arange(19.0), np.arange(25.0)])
    with pytest.raises(ValueError, match=r"demos\[0\].*do not determine"):
        tp.RBFBasis(5, 30, ridge=0.0).fit_demos([np.zeros((3, 2)), np.zeros((9, 2))])


def test_model_fits_recorded_demos_and_keeps_tensors_unchanged():
    basis = tp.RBFBasis(6, 40)
    t = torch.linspace(0, 1, 40, dtype=torch.float64)
    tensor = torch.stack(
        [torch.stack([a * t, torch.cos(2 * t) * a], -1) for a in (0.5, 1.0, 1.5, 2.0)]
    )
    a = tp.BayesianProMP(basis, blocks={"q": 2}, n_components=1).fit(tensor)
    torch.testing.assert_close(a.weights_, basis.fit(tensor))
    assert a.durations_ is None and a.duration_ is None
    rng = np.random.default_rng(0)
    demos, times = [], []
    for amp, n in zip((0.5, 1.0, 1.5, 2.0), (30, 45, 61, 52)):
        stamps = np.cumsum(rng.uniform(0.01, 0.05, n))
        s = (stamps - stamps[0]) / (stamps[-1] - stamps[0])
        demos.append(np.stack([amp * s, np.cos(2 * s) * amp], -1))
        times.append(stamps)
    b = tp.BayesianProMP(basis, blocks={"q": 2}, n_components=1).fit(demos, times=times)
    # the same smooth curves, sampled differently: the same reconstructed movements
    assert (basis.trajectory(b.weights_) - basis.trajectory(a.weights_)).abs().max() < 5e-3
    np.testing.assert_allclose(b.durations_.numpy(), [s[-1] - s[0] for s in times])
    with pytest.raises(ValueError, match=r"demos\[3\] has 3 columns"):
        b.fit(demos[:3] + [np.zeros((10, 3))])


def test_missing_blocks_make_one_state_block_and_a_named_goal_gets_a_clear_message():
    basis = tp.RBFBasis(5, 20)
    t = torch.linspace(0, 1, 20, dtype=torch.float64)
    demos = torch.stack([torch.stack([a * t, t, -a * t], -1) for a in (0.5, 1.0, 1.5, 2.0)])
    model = tp.BayesianProMP(basis, n_components=1).fit(demos)
    assert model.blocks == {"state": 3}
    with pytest.raises(
        ValueError, match=r"goal block 'ball' does not exist; valid block names are \['state'\]"
    ):
        model.goal_policy(torch.zeros(1, 1), tp.Goal("ball", (0,)), output="state")


def test_bic_rule_finds_separate_styles_and_stays_small_otherwise():
    rng = np.random.default_rng(0)
    one_style = rng.normal(size=(12, 40)) * 0.1
    assert bic_n_components(one_style) == 1
    two_styles = np.concatenate(
        [rng.normal(size=(10, 40)) * 0.1, 3.0 + rng.normal(size=(10, 40)) * 0.1]
    )
    assert bic_n_components(two_styles) == 2
    three = np.concatenate([c + rng.normal(size=(8, 40)) * 0.1 for c in (0.0, 3.0, -3.0)])
    assert bic_n_components(three) == 3
    assert bic_n_components(two_styles[:3]) == 1  # too few demos to tell


def test_bic_rule_is_used_by_the_model():
    basis = tp.RBFBasis(5, 30)
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 30)
    demos = [np.stack([c * t + 0.02 * rng.normal(size=30)], -1) for c in [0.0] * 6 + [2.0] * 6]
    model = tp.BayesianProMP(basis, blocks={"q": 1}, n_components="bic").fit(demos)
    assert model.n_components_ == 2


def test_durations_survive_save_and_load(tmp_path):
    basis = tp.RBFBasis(5, 30)
    t = np.linspace(0, 1, 20)
    demos = [np.stack([a * t], -1) for a in (0.5, 1.0, 1.5)]
    times = [np.linspace(0.0, d, 20) for d in (1.0, 2.0, 3.0)]
    model = tp.BayesianProMP(basis, blocks={"q": 1}, n_components=1).fit(demos, times=times)
    back = tp.BayesianProMP.load(model.save(tmp_path / "m.safetensors"))
    np.testing.assert_allclose(back.durations_.numpy(), [1.0, 2.0, 3.0])
    assert back.duration_ == pytest.approx(2.0)
