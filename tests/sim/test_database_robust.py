"""Database files and cache that fail cleanly: checked contents, clear cache errors, one build."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torchpromp.sim import DatabaseError, load_database, save_database
from torchpromp.sim import database as files
from torchpromp.sim.panda import database as dbmod

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def small():
    return load_database("small")


def _rewrite(path: Path, out: Path, **changes) -> Path:
    """``path`` with some arrays replaced and a valid checksum (a crafted, not a corrupt, file)."""
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = json.loads(str(arrays.pop("header")))
    arrays.update(changes)
    files._write_npz(out, arrays, {k: v for k, v in header.items() if k not in ("checksum",)})
    return out


@pytest.mark.parametrize(
    "change, field",
    [
        ("nan", "trajectories"),
        ("inf_goal", "goals"),
        ("short", "trajectories"),
        ("three_goals", "goals"),
        ("int_targets", "targets"),
    ],
)
def test_valid_checksum_but_bad_contents_are_rejected(tmp_path, small, change, field):
    path = save_database(small, tmp_path / "db.npz")
    with np.load(path) as archive:
        traj, goals = archive["trajectories"].copy(), archive["goals"].copy()
        kinds, targets = archive["kinds"].copy(), archive["targets"]
    changes = {
        "nan": {
            "trajectories": np.where(np.arange(traj.shape[1])[None, :, None] == 5, np.nan, traj)
        },
        "inf_goal": {"goals": np.where(goals > 0, np.inf, goals)},
        "short": {"trajectories": traj[:, :10]},
        "three_goals": {"goals": goals[:3]},
        "bad_kind": {"kinds": np.where(kinds == "place", "plonk", kinds)},
        "int_targets": {"targets": targets.astype(np.int64)},
    }[change]
    crafted = _rewrite(path, tmp_path / "crafted.npz", **changes)
    with pytest.raises(DatabaseError, match=field) as info:
        load_database(crafted)
    assert "crafted.npz" in str(info.value)


def test_a_file_that_is_not_a_zip_gets_a_clean_message(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("hello, not an archive")
    with pytest.raises(DatabaseError, match="not a database file") as info:
        load_database(path)
    assert "pickle" not in str(info.value)


@pytest.mark.parametrize("name", [123, None, 1.5, b"small"])
def test_load_database_rejects_non_path_names(name):
    with pytest.raises(TypeError, match="name"):
        load_database(name)


def test_subset_out_of_range_names_the_index(small):
    with pytest.raises(ValueError, match="index .*out of range.*24"):
        small.subset([100])
    with pytest.raises(ValueError, match="index .*mask"):
        small.subset(np.ones(3, dtype=bool))
    with pytest.raises(TypeError, match="index"):
        small.subset([0.5])
    assert len(small.subset([-1, 0])) == 2


def _no_packaged(monkeypatch, tmp_path):
    monkeypatch.setattr(dbmod, "_PACKAGED", tmp_path / "nothing")

    def must_not_run(*args, **kwargs):
        raise AssertionError("generation started before the cache was checked")

    monkeypatch.setattr(dbmod, "generate_database", must_not_run)


def test_empty_cache_variable_is_a_clear_error(monkeypatch, tmp_path):
    _no_packaged(monkeypatch, tmp_path)
    monkeypatch.setenv("TORCHPROMP_CACHE", "")
    with pytest.raises(ValueError, match="TORCHPROMP_CACHE is set but empty"):
        load_database("small")


@pytest.mark.parametrize("kind", ["a_file", "read_only"])
def test_unwritable_cache_fails_up_front(monkeypatch, tmp_path, kind):
    _no_packaged(monkeypatch, tmp_path)
    cache = tmp_path / "cache"
    if kind == "a_file":
        cache.write_text("x")
    else:
        if os.geteuid() == 0:
            pytest.skip("root can write to read-only folders")
        cache.mkdir()
        cache.chmod(0o500)
    monkeypatch.setenv("TORCHPROMP_CACHE", str(cache))
    with pytest.raises(DatabaseError, match="TORCHPROMP_CACHE") as info:
        load_database("small")
    assert str(cache) in str(info.value)


_BUILD = """
import sys, torchpromp.sim.panda.database as d
d._PACKAGED = d.Path(sys.argv[1]) / "nothing"
d.PRESETS["small"] = dict(n_place=1, n_throw=1, seed=4, dtype="float32")
real = d.generate_database
def logged(*args, **kwargs):
    with open(sys.argv[2], "a") as log:
        log.write("build\\n")
    return real(*args, **kwargs)
d.generate_database = logged
if __name__ == "__main__":
    db = d.load_database("small", n_workers=1, progress=False)
    print(float(db.trajectories.sum()))
"""


def test_two_processes_share_one_database_build(tmp_path):
    script = tmp_path / "build.py"
    script.write_text(_BUILD)
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "TORCHPROMP_CACHE": str(tmp_path / "cache"),
        "OMP_NUM_THREADS": "1",
    }
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(tmp_path), str(tmp_path / "log")],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert (tmp_path / "log").read_text() == "build\n"  # built once, the other process waited
    assert outs[0][0].split()[-1] == outs[1][0].split()[-1]
    assert not list((tmp_path / "cache").glob("*.chunks"))
