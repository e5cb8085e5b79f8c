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
from torchpromp import model_file

DATA = Path(__file__).resolve().parent / "data"
OLD = (
    DATA / "promp_written_before_hashes.safetensors"
)  # written by torchpromp before content hashes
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
    if rehash:  # a crafted file: integrity record recomputed, so only the bounds can catch it
        meta = {
            **meta,
            "integrity": json.dumps(model_file._integrity_record(meta["config"], tensors)),
        }
    save_file(tensors, str(path), metadata=meta)
    return path


def test_a_file_written_before_hashes_still_loads_with_a_warning():
    with pytest.warns(UserWarning, match="no content hash"):
        model = tp.BayesianProMP.load(OLD)
    expected = np.load(DATA / "promp_written_before_hashes_policy.npy")  # the old code's policy
    assert np.array_equal(
        model.goal_policy(GOAL, tp.Goal("object", (0, 1)), "robot").numpy(), expected
    )


def test_round_trip_is_verified_and_silent(saved):
    meta, _ = _parts(saved)
    assert set(json.loads(meta["integrity"])["tensors"]) >= {"weights", "bgmm.means_"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = tp.BayesianProMP.load(saved)
    assert np.array_equal(
        model.goal_policy(GOAL, tp.Goal("object", (0, 1)), "robot").numpy(),
        np.load(DATA / "promp_written_before_hashes_policy.npy"),
    )


def test_sign_bit_flip_in_means_is_caught(saved, tmp_path):
    meta, tensors = _parts(saved)
    means = tensors["bgmm.means_"].clone()
    raw = means.view(torch.int64)
    raw.view(-1)[3] ^= torch.tensor(-(2**63), dtype=torch.int64)  # the sign bit of one entry
    assert means.view(-1)[3] == -tensors["bgmm.means_"].view(-1)[3]
    path = _write(tmp_path / "flipped.safetensors", meta, {**tensors, "bgmm.means_": means})
    with pytest.raises(
        ValueError, match=r"flipped.safetensors: tensor 'bgmm.means_' fails its content hash"
    ):
        tp.BayesianProMP.load(path)


def test_any_single_byte_flip_in_the_data_is_caught(saved, tmp_path):
    data = bytearray(saved.read_bytes())
    start = 8 + int.from_bytes(data[:8], "little")
    for offset in np.random.default_rng(0).choice(np.arange(start, len(data)), 12, replace=False):
        flipped = bytearray(data)
        flipped[offset] ^= 0x01
        path = tmp_path / f"byte_{offset}.safetensors"
        path.write_bytes(bytes(flipped))
        with pytest.raises(
            ValueError, match=f"byte_{offset}.safetensors: tensor '.*' fails its content hash"
        ):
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
    path = _write(
        tmp_path / "big.safetensors", {**meta, "config": json.dumps(config)}, tensors, rehash
    )
    start = time.perf_counter()
    with pytest.raises(ValueError, match="big.safetensors: config field 'basis.n_steps'"):
        tp.BayesianProMP.load(path)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize(
    "field, change, match",
    [
        ("n_basis", 7, "basis.centers"),
        ("blocks", [["robot", 2], ["object", 2]], "weights"),
        ("blocks", [["robot", 0]], "blocks"),
        ("width", "wide", "basis.width"),
        ("n_basis", True, "n_basis"),
    ],
)
def test_crafted_header_inconsistent_with_tensors(saved, tmp_path, field, change, match):
    meta, tensors = _parts(saved)
    config = json.loads(meta["config"])
    if field == "blocks":
        config["blocks"] = change
    else:
        config["basis"][field] = change
    path = _write(
        tmp_path / "crafted.safetensors", {**meta, "config": json.dumps(config)}, tensors, True
    )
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
        with pytest.raises(
            ValueError, match="missing.safetensors: tensor 'bgmm.means_' is missing"
        ):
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


# ----------------------------------------------- crafted files: every entry checked before use
def _crafted(
    saved: Path, tmp_path: Path, config_edit=None, tensor_edit=None, name="crafted"
) -> Path:
    """``saved`` with its config and / or tensors edited and the content hashes recomputed."""
    meta, tensors = _parts(saved)
    config = json.loads(meta["config"])
    if config_edit is not None:
        config_edit(config)
    if tensor_edit is not None:
        tensor_edit(tensors)
    return _write(
        tmp_path / f"{name}.safetensors", {**meta, "config": json.dumps(config)}, tensors, True
    )


def test_oversized_basis_is_refused_before_any_allocation(saved, tmp_path, monkeypatch):
    """The issue's 80 GB file: n_basis and n_steps each in range, their product not."""

    def config_edit(config):
        config["blocks"] = [["robot", 1]]
        config["basis"].update(n_basis=10**4, n_steps=10**6)

    def tensor_edit(tensors):
        d = 10**4
        tensors.update(
            {
                "basis.centers": torch.linspace(0, 1, d, dtype=torch.float64),
                "weights": torch.zeros(2, d, dtype=torch.float64),
                "bgmm.means_": torch.zeros(1, 4, d, dtype=torch.float64),
            }
        )

    path = _crafted(saved, tmp_path, config_edit, tensor_edit, "huge")
    assert path.stat().st_size < 2**20

    def no_basis(*args, **kwargs):
        raise AssertionError("a basis was built for a file that must be refused")

    monkeypatch.setattr(tp.RBFBasis, "__init__", no_basis)
    monkeypatch.setattr(torch, "zeros", no_basis)  # nor any large tensor made by the loader
    start = time.perf_counter()
    with pytest.raises(
        ValueError,
        match=r"huge.safetensors: config fields 'basis.n_basis' \* 'basis.n_steps' "
        r"= 10000 \* 1000000 = 10000000000 exceeds",
    ):
        tp.BayesianProMP.load(path)
    assert time.perf_counter() - start < 1.0


def _set(section, key, value):
    def edit(config):
        (
            config
            if section is None
            else config[section]
            if "." not in section
            else config[section.split(".")[0]][section.split(".")[1]]
        )[key] = value

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (
            _set("basis", "n_basis", 5000),
            r"config fields 'basis.n_basis' \* 'blocks' give 5000 \* 3 = 15000 weights",
        ),
        (
            _set(None, "n_components", "x"),
            r"config field 'n_components' must be an integer >= 1; got 'x'",
        ),
        (
            _set("bgmm.params", "n_components", "x"),
            r"config field 'bgmm.params.n_components' must be an integer",
        ),
        (
            _set("bgmm.params", "n_components", 3),
            r"tensor 'bgmm.means_' holds 4 components; config field "
            r"'bgmm.params.n_components' says 3",
        ),
        (
            _set("bgmm.params", "n_neighbours", 3),
            r"config field 'bgmm.params' names 'n_neighbours'",
        ),
        (
            _set(None, "mean_precision_prior", -1.0),
            r"config field 'mean_precision_prior' must be a finite number > 0",
        ),
        (
            _set(None, "covariance_prior", "big"),
            r"config field 'covariance_prior' must be a finite number > 0",
        ),
        (_set(None, "random_state", 1.5), r"config field 'random_state' must be an integer >= 0"),
        (
            _set(None, "residual_variance", -0.5),
            r"config field 'residual_variance' must be a finite number >= 0 or null",
        ),
        (_set("basis", "ridge", -1e-3), r"config field 'basis.ridge' must be a finite number >= 0"),
        (
            _set("basis", "n_steps", 1),
            r"config field 'basis.n_steps' must be an integer in \[2, 1000000\]",
        ),
        (_set("bgmm", "batched", "no"), r"config field 'bgmm.batched' must be true or false"),
        (
            _set("bgmm.priors", "degrees_of_freedom", 0),
            r"config field 'bgmm.priors.degrees_of_freedom' must be",
        ),
        (
            _set(None, "blocks", [["robot", 1], ["robot", 2]]),
            r"config field 'blocks' repeats a block name",
        ),
        (_set(None, "bgmm_options", []), r"config field 'bgmm_options' must be a JSON object"),
    ],
)
def test_crafted_config_names_the_field(saved, tmp_path, edit, match):
    with pytest.raises(ValueError, match="crafted.safetensors: " + match):
        tp.BayesianProMP.load(_crafted(saved, tmp_path, edit))


def _tensor(name, change):
    def edit(tensors):
        tensors[name] = change(tensors[name].clone()).contiguous()

    return edit


def _negate_first(t):
    t.view(-1)[0] = -abs(t.view(-1)[0])
    return t


@pytest.mark.parametrize(
    "edit, match",
    [
        (
            _tensor("weights", lambda t: t.to(torch.int64)),
            r"tensor 'weights' has dtype I64; expected one of F64, F32",
        ),
        (
            _tensor("weights", lambda t: t.to(torch.float32)),
            r"tensors mix floating dtypes \['F32', 'F64'\]",
        ),
        (
            _tensor("weights", lambda t: t[None]),
            r"tensor 'weights' has shape \(1, 5, 15\); expected \(N, 15\)",
        ),
        (
            _tensor("bgmm.factor", lambda t: t[..., :-3]),
            r"tensor 'bgmm.factor' has shape \(1, 4, 6, 12\); expected",
        ),
        (
            _tensor("bgmm.capacitance_cholesky", lambda t: t[..., :-1, :-1]),
            r"tensor 'bgmm.capacitance_cholesky' has shape \(1, 4, 5, 5\); expected \(1, 4, 6, 6\)",
        ),
        (
            _tensor("bgmm.shift", lambda t: t[:, :3]),
            r"tensor 'bgmm.shift' has shape \(1, 3\); expected \(1, 4\)",
        ),
        (
            _tensor("bgmm.n_iter", lambda t: t.to(torch.float64)),
            r"tensor 'bgmm.n_iter' has dtype F64; expected one of I64",
        ),
        (
            _tensor("bgmm.mean_precision_", _negate_first),
            r"tensor 'bgmm.mean_precision_' must be > 0 everywhere",
        ),
        (
            _tensor("bgmm.weight_concentration_b", lambda t: t * 0),
            r"tensor 'bgmm.weight_concentration_b' must be > 0",
        ),
        (_tensor("bgmm.shift", _negate_first), r"tensor 'bgmm.shift' must be > 0 everywhere"),
        (
            _tensor("bgmm.degrees_of_freedom_", lambda t: t * 0 + 14),
            r"tensor 'bgmm.degrees_of_freedom_' must exceed d - 1 = 14",
        ),
        (
            _tensor("bgmm.capacitance_cholesky", lambda t: -t),
            r"tensor 'bgmm.capacitance_cholesky' must be a Cholesky",
        ),
        (
            lambda tensors: tensors.update(extra=torch.zeros(2)),
            r"tensor 'extra' is not part of the model format",
        ),
        (
            lambda tensors: tensors.pop("bgmm.shift"),
            r"tensor 'bgmm.factor' .*|tensor 'bgmm.shift' is missing",
        ),
        (lambda tensors: tensors.pop("bgmm.converged"), r"tensor 'bgmm.converged' is missing"),
    ],
)
def test_crafted_tensor_names_the_entry(saved, tmp_path, edit, match):
    with pytest.raises(ValueError, match="crafted.safetensors: " + match):
        tp.BayesianProMP.load(_crafted(saved, tmp_path, tensor_edit=edit))


def test_file_over_the_size_limit_is_refused_unread(saved, monkeypatch):
    monkeypatch.setattr(model_file, "MAX_FILE_BYTES", saved.stat().st_size - 1)
    with pytest.raises(
        ValueError, match=rf"{saved.name}: the file has {saved.stat().st_size} bytes, more than"
    ):
        tp.BayesianProMP.load(saved)


def test_header_byte_range_that_does_not_fit_its_shape(saved, tmp_path):
    data = bytearray(saved.read_bytes())
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    header["weights"]["shape"] = [5, 16]  # 8 more bytes than its byte range holds
    raw = json.dumps(header, separators=(",", ":")).encode()
    assert len(raw) <= n
    raw = raw.ljust(n)  # safetensors pads its header with spaces
    path = tmp_path / "range.safetensors"
    path.write_bytes(bytes(data[:8]) + raw + bytes(data[8 + n :]))
    with pytest.raises(
        ValueError,
        match=r"range.safetensors: tensor 'weights' has byte range .* does not hold "
        r"its F64 shape \(5, 16\)",
    ):
        tp.BayesianProMP.load(path)


def test_a_valid_crafted_edit_still_loads(saved, tmp_path):
    """The checks refuse what is wrong, not what is merely unusual: a recomputed hash of a sound file."""
    path = _crafted(saved, tmp_path, _set(None, "random_state", 7))
    assert tp.BayesianProMP.load(path).random_state == 7


def test_recorded_demos_round_trip_keeps_durations_and_residual_variance(tmp_path):
    """A model fitted to recorded demos scores them the same after save / load: the default
    ``noise=None`` of ``log_likelihood`` is the stored residual variance."""
    demos = tp.datasets.load_lasa("Angle")
    model = tp.BayesianProMP(tp.RBFBasis(8), blocks=demos.blocks, n_components=1).fit(
        demos.trajectories[:4], demos.times[:4]
    )
    assert model.residual_variance_ > 0
    loaded = tp.BayesianProMP.load(model.save(tmp_path / "angle.safetensors"))
    assert loaded.residual_variance_ == model.residual_variance_
    assert loaded.duration_ == model.duration_
    args = (demos.trajectories[4:], demos.times[4:])
    assert torch.equal(loaded.log_likelihood(*args), model.log_likelihood(*args))
