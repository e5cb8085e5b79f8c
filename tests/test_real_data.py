"""Real recorded demonstrations (the bundled LASA handwriting subset): leave-one-out conditioning
on the held-out demo's start and end, against the unconditioned prior mean, in mm and in metres."""

import warnings

import numpy as np
import pytest

import torchpromp as tp
from torchpromp.basis import normalised_phases

#: The bundled single-style sets.
SHAPES = ("Angle", "CShape", "GShape", "Sshape")


def leave_one_out(shape, units):
    """Per fold: RMSE (in mm) of the conditioned mean and of the prior mean, and the conditioned
    mean's distance from the held-out start and end (mm)."""
    demos = tp.datasets.load_lasa(shape, units=units)
    to_mm = 1.0 if units == "mm" else 1000.0
    out = []
    for i in range(len(demos)):
        keep = [j for j in range(len(demos)) if j != i]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # convergence of the variational fit on 6 demos
            model = tp.BayesianProMP(tp.RBFBasis(), blocks=demos.blocks).fit(
                [demos.trajectories[j] for j in keep], [demos.times[j] for j in keep]
            )
        held = demos.trajectories[i]
        phase = normalised_phases(demos.times[i])
        cond = model.condition_on_via_points(
            [tp.ViaPoint("pen", held[0], phase=0.0), tp.ViaPoint("pen", held[-1], phase=1.0)]
        )
        c = cond.moments(phase).mean.numpy()
        p = model.trajectory_moments(phase).mean.numpy()
        rmse = lambda x: to_mm * float(np.sqrt(((x - held) ** 2).sum(-1).mean()))
        ends = to_mm * max(np.abs(c[0] - held[0]).max(), np.abs(c[-1] - held[-1]).max())
        out.append((rmse(c), rmse(p), ends))
    return np.array(out)


@pytest.fixture(scope="module")
def folds():
    """The four sets in mm, and Angle in metres too."""
    found = {(shape, "mm"): leave_one_out(shape, "mm") for shape in SHAPES}
    found["Angle", "m"] = leave_one_out("Angle", "m")
    return found


def test_conditioned_mean_passes_through_the_held_out_start_and_end(folds):
    for key, f in folds.items():
        assert f[:, 2].max() < 1e-6, key
        assert np.isfinite(f).all()


def test_conditioning_beats_the_prior_mean_on_recorded_handwriting(folds):
    """Conditioning on the held-out demo's start and end beats the unconditioned mean in most of
    the 28 folds of the four sets and by 10 % in mean RMSE (measured: 19 / 28 folds, 3.65 against
    4.04 mm; Angle alone is a draw, 3 / 7 folds, 4.22 against 4.13 mm)."""
    f = np.concatenate([folds[shape, "mm"] for shape in SHAPES])
    assert (f[:, 0] < f[:, 1]).sum() >= 17
    assert f[:, 0].mean() < 0.95 * f[:, 1].mean()


def test_the_same_answers_in_mm_and_in_metres(folds):
    """The defaults follow the data's units: the same folds in mm and in metres agree."""
    np.testing.assert_allclose(folds["Angle", "mm"], folds["Angle", "m"], rtol=0.02, atol=1e-6)


def test_bundled_lasa_sets_load_in_mm_and_metres():
    for name in tp.datasets.LASA_NAMES:
        demos, vel = tp.datasets.load_lasa(name, velocities=True)
        assert len(demos) == 7 and demos.blocks == {"pen": 2}
        for y, t, v in zip(demos.trajectories, demos.times, vel):
            assert (
                y.shape == (200, 2) and v.shape == (200, 2) and t[0] == 0 and (np.diff(t) > 0).all()
            )
            np.testing.assert_allclose(y[-1], 0.0, atol=1e-9)  # every demo ends at the origin
            # the recorded velocity is the time derivative of the position (mm/s, s)
            fd = (y[2:] - y[:-2]) / (t[2:] - t[:-2])[:, None]
            assert np.linalg.norm(fd - v[1:-1]) < 0.1 * np.linalg.norm(v[1:-1])
        metres = tp.datasets.load_lasa(name, units="m")
        np.testing.assert_allclose(metres.trajectories[3], demos.trajectories[3] / 1000)
        np.testing.assert_array_equal(metres.times[3], demos.times[3])
        assert len(set(tp.datasets.lasa_styles(name))) == (
            3 if name == "Multi_Models_1" else 2 if name.startswith("Multi") else 1
        )
    with pytest.raises(ValueError, match="bundled LASA sets"):
        tp.datasets.load_lasa("Zshape")
    with pytest.raises(ValueError, match="units must be one of"):
        tp.datasets.load_lasa("CShape", units="cm")


@pytest.mark.parametrize(
    "name", [n for n in tp.datasets.LASA_NAMES if n.startswith("Multi_Models")]
)
@pytest.mark.parametrize("units", ["mm", "m"])
def test_the_default_model_separates_the_recorded_movement_styles(name, units):
    """Each mixed LASA set (2-3 styles in 7 demos): the default model's components are the styles
    (adjusted Rand index 1 against the labels shipped with the data), with finite moments."""
    from sklearn.metrics import adjusted_rand_score

    demos = tp.datasets.load_lasa(name, units=units)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence of the variational fit on 7 demos
        model = tp.BayesianProMP(tp.RBFBasis(), blocks=demos.blocks).fit(
            demos.trajectories, demos.times
        )
    labels = model.bgmm_.predict(model.weights_)
    assert adjusted_rand_score(tp.datasets.lasa_styles(name), labels) == 1.0
    std = model.trajectory_moments(np.linspace(0, 1, 50)).std
    assert bool(np.isfinite(std.numpy()).all())
