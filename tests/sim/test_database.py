"""Database: shipped small set, round trip, corrupt / truncated / foreign files, atomic writes,
determinism across worker counts, resumption from checkpoints."""

import json
import os

import numpy as np
import pytest
import torch

from torchpromp.sim import Database, DatabaseError, generate_database, load_database, save_database
from torchpromp.sim.panda import database as dbmod
from torchpromp.sim.panda.constants import DT, GOAL_SPACE, JOINT_LOWER, JOINT_UPPER, VELOCITY_LIMITS

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def small():
    return load_database("small")


@pytest.fixture(scope="module")
def tiny():
    return generate_database(1, 2, seed=11, n_workers=1, progress=False)


def test_small_database_is_shipped_and_consistent(small):
    assert len(small) == 24 and small.trajectories.shape == (24, 639, 10)
    assert small.trajectories.dtype == torch.float64
    assert (small.kinds == "place").sum() == 12 and (small.kinds == "throw").sum() == 12
    # goals are where the can ended, and the oracle hit its targets within 2 cm
    torch.testing.assert_close(small.goals, small.trajectories[:, -1, 7:9])
    assert float(small.errors.max()) < 0.02
    (x_lo, x_hi), (y_lo, y_hi) = GOAL_SPACE
    assert ((small.targets[:, 0] >= x_lo) & (small.targets[:, 0] <= x_hi)).all()
    assert ((small.targets[:, 1] >= y_lo) & (small.targets[:, 1] <= y_hi)).all()
    assert (dbmod._PACKAGED / "small.npz").stat().st_size < 2_000_000


def test_every_demo_respects_the_urdf_joint_limits(small):
    commands = small.commands.numpy()
    speed = np.abs(np.diff(commands, axis=1)) / DT  # (N, T - 1, 7) rad/s
    assert (speed <= VELOCITY_LIMITS * (1 + 1e-6)).all()  # float32 storage slack
    assert (commands >= JOINT_LOWER - 1e-6).all() and (commands <= JOINT_UPPER + 1e-6).all()
    recorded = np.abs(np.diff(small.trajectories[:, :, :7].numpy(), axis=1)) / DT
    assert (recorded <= VELOCITY_LIMITS).all()  # what the robot really did


def test_replaying_the_commands_reproduces_the_demos(tiny):
    from torchpromp.sim import rollout_many

    assert torch.equal(rollout_many(tiny.commands, n_workers=1), tiny.trajectories)


def test_round_trip(tmp_path, tiny):
    path = save_database(tiny, tmp_path / "db.npz")
    back = load_database(path)
    for name in ("trajectories", "goals", "targets", "commands"):
        assert torch.equal(getattr(back, name), getattr(tiny, name))
    assert back.kinds.tolist() == tiny.kinds.tolist() and back.seed == 11
    assert isinstance(back, Database) and len(back.subset(back.kinds == "throw")) == 2


def test_corrupt_and_truncated_files_are_rejected(tmp_path, tiny):
    path = save_database(tiny, tmp_path / "db.npz")
    data = bytearray(path.read_bytes())
    truncated = tmp_path / "half.npz"
    truncated.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(DatabaseError, match="truncated or corrupt"):
        load_database(truncated)
    data[len(data) // 3] ^= 0xFF
    flipped = tmp_path / "flipped.npz"
    flipped.write_bytes(bytes(data))
    with pytest.raises(DatabaseError):
        load_database(flipped)
    with pytest.raises(DatabaseError, match="no database file"):
        load_database(tmp_path / "missing.npz")


def test_checksum_and_version_are_checked(tmp_path, tiny):
    path = save_database(tiny, tmp_path / "db.npz")
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = json.loads(str(arrays.pop("header")))
    arrays["goals"] = arrays["goals"] + 1e-3  # tampered data, old checksum
    np.savez(tmp_path / "tampered.npz", header=np.array(json.dumps(header)), **arrays)
    with pytest.raises(DatabaseError, match="checksum"):
        load_database(tmp_path / "tampered.npz")
    header["format_version"] = 999
    np.savez(tmp_path / "future.npz", header=np.array(json.dumps(header)), **arrays)
    with pytest.raises(DatabaseError, match="format version"):
        load_database(tmp_path / "future.npz")


def test_write_is_atomic(tmp_path, tiny, monkeypatch):
    path = save_database(tiny, tmp_path / "db.npz")
    before = path.read_bytes()

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("power cut mid-write")

    monkeypatch.setattr(dbmod.np, "savez_compressed", crash)
    with pytest.raises(KeyboardInterrupt):
        save_database(tiny.subset([0]), path)
    assert path.read_bytes() == before  # the old file is intact
    assert os.listdir(tmp_path) == ["db.npz"]  # no temporary file left behind


def test_generation_is_independent_of_workers_and_resumes(tmp_path, tiny, monkeypatch):
    parallel = generate_database(
        1, 2, seed=11, n_workers=2, chunk_size=2, checkpoint_dir=tmp_path / "chunks", progress=False
    )
    assert torch.equal(parallel.trajectories, tiny.trajectories)
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == [
        "chunk_00000.npz",
        "chunk_00001.npz",
    ]

    def no_simulation(task):
        raise AssertionError("a checkpointed chunk was recomputed")

    monkeypatch.setattr(dbmod, "_demo_task", no_simulation)
    resumed = generate_database(
        1, 2, seed=11, n_workers=1, chunk_size=2, checkpoint_dir=tmp_path / "chunks", progress=False
    )
    assert torch.equal(resumed.trajectories, tiny.trajectories)


def test_a_corrupt_cached_database_is_regenerated(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHPROMP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(dbmod, "_PACKAGED", tmp_path / "packaged")
    monkeypatch.setitem(dbmod.PRESETS, "small", dict(n_place=1, n_throw=1, seed=4, dtype="float32"))
    (tmp_path / "packaged").mkdir()
    (tmp_path / "packaged" / "small.npz").write_bytes(b"PK\x03\x04 half a file")
    with pytest.warns(RuntimeWarning, match="regenerating"):
        db = load_database("small", n_workers=1, progress=False)
    assert len(db) == 2 and dbmod._cache_path("small").exists()
    assert not dbmod._cache_path("small").with_suffix(".chunks").exists()
    assert torch.equal(load_database("small").trajectories, db.trajectories)  # now from the cache


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_place=-1, n_throw=1), "n_place"),
        (dict(n_place=1, n_throw=1.5), "n_throw"),
        (dict(n_place=0, n_throw=0), "at least 1"),
    ],
)
def test_bad_generation_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        generate_database(**kwargs)


def test_unknown_name():
    with pytest.raises(ValueError, match="full"):
        load_database("medium")


@pytest.mark.slow
def test_full_database():
    db = load_database("full")
    assert len(db) == 460 and (db.kinds == "place").sum() == 200
    assert float(db.errors.max()) < 0.02
    assert (np.abs(np.diff(db.commands.numpy(), axis=1)) / DT <= VELOCITY_LIMITS).all()
    assert (
        np.abs(np.diff(db.trajectories[:, :, :7].numpy(), axis=1)) / DT <= VELOCITY_LIMITS
    ).all()
    index = np.random.default_rng(0).choice(len(db), 6, replace=False)
    from torchpromp.sim import rollout_many

    assert torch.equal(rollout_many(db.commands[index]), db.trajectories[index])


def test_a_database_from_another_oracle_version_is_regenerated(tmp_path, monkeypatch, tiny):
    import dataclasses

    monkeypatch.setenv("TORCHPROMP_CACHE", str(tmp_path))
    monkeypatch.setattr(dbmod, "_PACKAGED", tmp_path / "nothing")
    monkeypatch.setitem(
        dbmod.PRESETS, "small", {"n_place": 1, "n_throw": 2, "seed": 11, "dtype": "float64"}
    )
    stale = dataclasses.replace(
        tiny,
        trajectories=tiny.trajectories + 1.0,
        meta={**tiny.meta, "oracle_version": dbmod.ORACLE_VERSION - 1},
    )
    save_database(stale, dbmod._cache_path("small"))
    with pytest.warns(RuntimeWarning, match="oracle version"):
        fresh = load_database("small", n_workers=1, progress=False)
    assert torch.equal(fresh.trajectories, tiny.trajectories)
