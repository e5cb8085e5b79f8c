"""Integrity of saved BayesianProMP files: content hash, bounded and consistent headers, clean errors."""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

import torchpromp as tp
from torchpromp import promp as promp_module

DATA = Path(__file__).resolve().parent / "data"
OLD = DATA / "promp_written_before_hashes.safetensors"   # written by torchpromp before content hashes
GOAL = torch.tensor([[1.2, 1.0]], dtype=torch.float64)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = tp.BayesianProMP.load(OLD)
    path = model.save(tmp_path_factory.mktemp("m") / "model.safetensors")
    return path


def _parts(path: Path):
    with safe_open(str(path), framework="pt") as f:
        names = list(f.keys())  # a safetensors handle
        return dict(f.metadata()), {k: f.get_tensor(k) for k in names}


def _write(path: Path, meta: dict, tensors: dict, rehash: bool = False) -> Path:
    if rehash:   # a crafted file: integrity record recomputed, so only the bounds can catch it
        meta = {**meta, "integrity": json.dumps(promp_module._integrity_record(meta["config"], tensors))}
    save_file(tensors, str(path), metadata=meta)
    return path


def test_a_file_written_before_hashes_still_loads_with_a_warning():
    with pytest.warns(UserWarning, match="no content hash"):
        model = tp.BayesianProMP.load(OLD)
    expected = np.load(DATA / "promp_written_before_hashes_policy.npy")   # the old code's policy
    assert np.array_equal(model.goal_policy(GOAL).numpy(), expected)


def test_round_trip_is_verified_and_silent(saved):
    meta, _ = _parts(saved)
    assert set(json.loads(meta["integrity"])["tensors"]) >= {"weights", "bgmm.means_"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = tp.BayesianProMP.load(saved)
    assert np.array_equal(model.goal_policy(GOAL).numpy(),
                          np.load(DATA / "promp_written_before_hashes_policy.npy"))


def test_sign_bit_flip_in_means_is_caught(saved, tmp_path):
    meta, tensors = _parts(saved)
    means = tensors["bgmm.means_"].clone()
    raw = means.view(torch.int64)
    raw.view(-1)[3] ^= torch.tensor(-2**63, dtype=torch.int64)   # the sign bit of one entry
    assert means.view(-1)[3] == -tensors["bgmm.means_"].view(-1)[3]
    path = _write(tmp_path / "flipped.safetensors", meta, {**tensors, "bgmm.means_": means})
    with pytest.raises(ValueError, match=r"flipped.safetensors: tensor 'bgmm.means_' fails its content hash"):
        tp.BayesianProMP.load(path)


def test_any_single_byte_flip_in_the_data_is_caught(saved, tmp_path):
    data = bytearray(saved.read_bytes())
    start = 8 + int.from_bytes(data[:8], "little")
    for offset in np.random.default_rng(0).choice(np.arange(start, len(data)), 12, replace=False):
        flipped = bytearray(data)
        flipped[offset] ^= 0x01
        path = tmp_path / f"byte_{offset}.safetensors"
        path.write_bytes(bytes(flipped))
        with pytest.raises(ValueError, match=f"byte_{offset}.safetensors: tensor '.*' fails its content hash"):
            tp.BayesianProMP.load(path)


def test_edited_width_in_the_header_names_the_field(saved, tmp_path):
    meta, tensors = _parts(saved)
    config = json.loads(meta["config"])
    config["basis"]["width"] *= 1.5
    path = _write(tmp_path / "width.safetensors", {**meta, "config": json.dumps(config)}, tensors)
    with pytest.raises(ValueError, match=r"width.safetensors: config field 'basis.width' fails"):
        tp.BayesianProMP.load(path)


@pytest.mark.parametrize("rehash", [False, True])
def test_huge_n_steps_fails_fast(saved, tmp_path, rehash):
    meta, tensors = _parts(saved)
    config = json.loads(meta["config"])
    config["basis"]["n_steps"] = 10**7
    path = _write(tmp_path / "big.safetensors", {**meta, "config": json.dumps(config)}, tensors, rehash)
    start = time.perf_counter()
    with pytest.raises(ValueError, match="big.safetensors: config field 'basis.n_steps'"):
        tp.BayesianProMP.load(path)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("field, change, match", [
    ("n_basis", 7, "basis.centers"), ("blocks", [["robot", 2], ["object", 2]], "weights"),
    ("blocks", [["robot", 0]], "blocks"), ("width", "wide", "basis.width"), ("n_basis", True, "n_basis")])
def test_crafted_header_inconsistent_with_tensors(saved, tmp_path, field, change, match):
    meta, tensors = _parts(saved)
    config = json.loads(meta["config"])
    if field == "blocks":
        config["blocks"] = change
    else:
        config["basis"][field] = change
    path = _write(tmp_path / "crafted.safetensors", {**meta, "config": json.dumps(config)}, tensors, True)
    with pytest.raises(ValueError, match=f"crafted.safetensors: .*{match}"):
        tp.BayesianProMP.load(path)


@pytest.mark.parametrize("rehash", [False, True])
def test_missing_tensor_names_it(saved, tmp_path, rehash):
    meta, tensors = _parts(saved)
    tensors.pop("bgmm.means_")
    if not rehash:
        meta.pop("integrity")
    path = _write(tmp_path / "missing.safetensors", meta, tensors, rehash)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="missing.safetensors: tensor 'bgmm.means_' is missing"):
            tp.BayesianProMP.load(path)


def test_nan_tensor_is_rejected_even_with_a_recomputed_hash(saved, tmp_path):
    meta, tensors = _parts(saved)
    tensors["weights"] = tensors["weights"].clone()
    tensors["weights"][0, 0] = float("nan")
    path = _write(tmp_path / "nan.safetensors", meta, tensors, True)
    with pytest.raises(ValueError, match="nan.safetensors: tensor 'weights' holds NaN"):
        tp.BayesianProMP.load(path)


def test_bad_config_json(saved, tmp_path):
    meta, tensors = _parts(saved)
    path = _write(tmp_path / "json.safetensors", {**meta, "config": meta["config"][:-5]}, tensors)
    with pytest.raises(ValueError, match="json.safetensors: the config metadata is not valid JSON"):
        tp.BayesianProMP.load(path)


@pytest.mark.parametrize("fraction", [0.0, 0.001, 0.01, 0.3, 0.9, 0.999])
def test_truncated_files_name_the_file(saved, tmp_path, fraction):
    data = saved.read_bytes()
    path = tmp_path / "cut.safetensors"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(ValueError, match="cut.safetensors"):
        tp.BayesianProMP.load(path)


def test_missing_folder_and_non_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="no model file"):
        tp.BayesianProMP.load(tmp_path / "absent.safetensors")
    with pytest.raises(ValueError, match="folder"):
        tp.BayesianProMP.load(tmp_path)
    with pytest.raises(TypeError, match="path"):
        tp.BayesianProMP.load(123)
