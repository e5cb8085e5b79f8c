"""Reading and writing recorded demonstrations: CSV folders and .npz, round trips and bad files."""

import numpy as np
import pytest

import torchpromp as tp
from torchpromp import demos as dm


def make_demos(n=3, seed=0):
    rng = np.random.default_rng(seed)
    trajs, times = [], []
    for i in range(n):
        T = 5 + 3 * i
        times.append(np.cumsum(rng.uniform(0.01, 0.1, T)))
        trajs.append(rng.normal(size=(T, 3)))
    return dm.Demonstrations(trajs, times, ["arm.0", "arm.1", "cup.0"])


def assert_same(a, b):
    assert a.columns == b.columns and a.blocks == b.blocks and len(a) == len(b)
    for x, y in zip(a.trajectories, b.trajectories):
        np.testing.assert_array_equal(x, y)  # exact: shortest round-trip float text
    for x, y in zip(a.times, b.times):
        np.testing.assert_array_equal(x, y)


def test_csv_folder_round_trip_and_block_inference(tmp_path):
    demos = make_demos()
    assert demos.blocks == {"arm": 2, "cup": 1}
    paths = dm.save_csv_folder(tmp_path, demos)
    assert [p.name for p in paths] == ["demo_000.csv", "demo_001.csv", "demo_002.csv"]
    back = dm.load_csv_folder(tmp_path)
    assert_same(demos, back)
    assert back.names == ["demo_000.csv", "demo_001.csv", "demo_002.csv"]
    given = dm.load_csv_folder(tmp_path, blocks={"all": 3})
    assert given.blocks == {"all": 3}


def test_npz_round_trip(tmp_path):
    demos = make_demos()
    back = dm.load_npz(dm.save_npz(tmp_path / "demos.npz", demos))
    assert_same(demos, back)
    untimed = dm.Demonstrations(demos.trajectories, None, demos.columns)
    assert dm.load_npz(dm.save_npz(tmp_path / "u.npz", untimed)).times is None


def write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "the file is empty"),
        ("t,arm.0\n0,1\n1,2\n", "line 1: no 'time' column"),
        ("time,arm.0\n0,1\n1,2,3\n", "line 3: 3 fields, but the header has 2"),
        ("time,arm.0\n0,1\n1,abc\n", "line 3: column 'arm.0' holds 'abc', which is not a number"),
        ("time,arm.0\n0,1\n1,nan\n", "line 3: column 'arm.0' is 'nan'"),
        ("time,arm.0\n0,1\n0.5,2\n0.5,3\n", "line 4: time 0.5 does not exceed"),
        ("time,arm.0\n0,1\n", "1 data row"),
    ],
)
def test_bad_csv_names_the_file_and_line(tmp_path, text, message):
    path = write(tmp_path / "bad.csv", text)
    with pytest.raises(ValueError, match="bad.csv") as info:
        dm.load_csv(path)
    assert message in str(info.value)


def test_folder_errors(tmp_path):
    with pytest.raises(ValueError, match="no files matching"):
        dm.load_csv_folder(tmp_path)
    write(tmp_path / "a.csv", "time,arm.0,arm.1\n0,1,2\n1,2,3\n")
    write(tmp_path / "b.csv", "time,arm.0,cup.0\n0,1,2\n1,2,3\n")
    with pytest.raises(ValueError, match=r"b.csv, line 1: columns .* differ from a.csv"):
        dm.load_csv_folder(tmp_path)
    (tmp_path / "b.csv").unlink()
    write(tmp_path / "b.csv", "time,x,y\n0,1,2\n1,2,3\n")
    with pytest.raises(ValueError, match="differ"):
        dm.load_csv_folder(tmp_path)


def test_block_inference_messages():
    with pytest.raises(ValueError, match="cannot infer blocks from column 0 'x'"):
        dm.blocks_from_columns(["x", "y"])
    with pytest.raises(ValueError, match="not contiguous"):
        dm.blocks_from_columns(["a.0", "b.0", "a.1"])
    with pytest.raises(ValueError, match="expected index 1"):
        dm.blocks_from_columns(["a.0", "a.2"])
    with pytest.raises(ValueError, match="have 2 dimensions but the demonstrations have 3"):
        dm.Demonstrations([np.zeros((2, 3))], None, ["a", "b", "c"], {"a": 2})


def test_bad_npz(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="x.npz: missing array 'format'"):
        dm.load_npz(tmp_path / "x.npz")
    write(tmp_path / "y.npz", "not a zip")
    with pytest.raises(ValueError, match="y.npz: not a readable .npz"):
        dm.load_npz(tmp_path / "y.npz")


def test_loaded_demos_fit_a_model(tmp_path):
    demos = make_demos(n=4)
    dm.save_csv_folder(tmp_path, demos)
    back = dm.load_csv_folder(tmp_path)
    basis = tp.RBFBasis(4, 30)
    model = tp.BayesianProMP(basis, blocks=back.blocks, n_components=1).fit(
        back.trajectories, times=back.times
    )
    assert model.weights_.shape == (4, 12)
    np.testing.assert_allclose(model.durations_.numpy(), [t[-1] - t[0] for t in demos.times])


@pytest.mark.parametrize(
    "trajectories, times, exc, message",
    [
        (
            [np.zeros((3, 1)), np.zeros((3, 1))],
            [np.arange(3.0), np.array([0.0, 1.0, 0.5])],
            ValueError,
            r"times\[1\] must be strictly increasing.*sample 2 is 0.5 after 1.0",
        ),
        (
            [np.zeros((3, 1))],
            [np.array([0.0, 1.0, 1.0])],
            ValueError,
            r"times\[0\] must be strictly increasing",
        ),
        ([np.zeros((3, 1))], [np.array([0.0, np.inf, 2.0])], ValueError, r"times\[0\] holds inf"),
        (
            [np.zeros((3, 1)), np.array([[0.0], [np.nan], [1.0]])],
            None,
            ValueError,
            r"trajectories\[1\] holds nan at sample 1, column 'arm.0'",
        ),
        ([np.full((2, 1), -np.inf)], None, ValueError, r"trajectories\[0\] holds -inf"),
        ([[["x"], ["y"]]], None, TypeError, r"trajectories\[0\] must be an array of numbers"),
        (
            [np.zeros((2, 1))],
            [["0", "later"]],
            TypeError,
            r"times\[0\] must be an array of numbers",
        ),
    ],
)
def test_the_constructor_refuses_bad_samples_and_times(trajectories, times, exc, message):
    with pytest.raises(exc, match=message):
        dm.Demonstrations(trajectories, times, ["arm.0"])


def test_what_the_constructor_accepts_save_csv_folder_can_write_and_load_back(tmp_path):
    """Strictly increasing finite times and finite samples: the files load back unchanged."""
    demos = dm.Demonstrations(
        [np.array([[0.0], [1e300], [-2.5]])], [np.array([-1.0, 0.0, 1e-9])], ["arm.0"]
    )
    assert_same(demos, dm.load_csv_folder(dm.save_csv_folder(tmp_path, demos)[0].parent))
