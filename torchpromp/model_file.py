"""The file format of a fitted :class:`~torchpromp.BayesianProMP`: safetensors + JSON, verified.

A model file is a `safetensors <https://huggingface.co/docs/safetensors>`_ file (no pickle: plain
tensors and string metadata). Its metadata holds ``config`` (JSON: format name and version, the
blocks, the basis settings, the model's and the BGMM's hyper-parameters) and ``integrity`` (JSON:
a SHA-256 per config field and per tensor, so that a damaged or hand-edited file is named field by
field). The tensors are ``weights (N, d)``, optional ``durations (N,)``, ``basis.centers (M,)``,
``covariance_prior`` (matrix priors only) and the fitted BGMM as ``bgmm.<name>``, every one with a
leading batch axis ``B`` (``1`` for an unbatched fit): ``means_ (B, K, d)``, the per-component
``weight_concentration_a``/``_b``, ``mean_precision_``, ``degrees_of_freedom_`` ``(B, K)``,
``mean_prior_ (B, d)``, optional ``covariance_prior_ (B, d, d)``, the covariance as
``covariances_`` + ``covariance_cholesky_ (B, K, d, d)`` or ``shift (B, K)`` + ``factor (B, K, r, d)``
+ ``capacitance_cholesky (B, K, r, r)``, and ``lower_bound``, ``n_iter``, ``converged (B,)``;
``d = n_basis · (sum of the block sizes)``. The config's optional ``residual_variance`` is the
model's ``residual_variance_`` (null when the model was fitted to weights; absent in older files).

Reading checks, in this order, so that a bad file is refused before anything large is allocated:

1. the file's size (at most :data:`MAX_FILE_BYTES`) and its header's length;
2. the header (tensor names, dtypes, shapes, byte ranges) and the config, parsed without the
   tensor data, and the config's content hashes;
3. the type and range of every config field, and products that size later allocations
   (``n_basis · n_steps`` for the basis matrix, ``d`` and ``B · K · d²`` for the covariances);
4. every tensor's dtype, rank and shape against the config;
5. the tensor data and their content hashes;
6. their values: finite, and positive where the maths needs it (concentrations, precisions,
   Cholesky diagonals, ``degrees_of_freedom_ > d - 1`` so that the predictive's degrees of freedom
   ``ν + 1 - d`` are positive).

Every error is a ``ValueError`` (``FileNotFoundError`` for a missing file) whose message starts with
the file's path and names the entry (``config field 'basis.n_steps'``, ``tensor 'bgmm.factor'``).
Files written before content hashes existed load with a ``UserWarning``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import torch

from ._io import atomic_write

if TYPE_CHECKING:  # the model imports this module's functions on use
    from .promp import BayesianProMP

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MAX_BASIS_ENTRIES",
    "MAX_COVARIANCE_ENTRIES",
    "MAX_FILE_BYTES",
    "MAX_WEIGHTS",
    "load",
    "save",
]

FORMAT = "torchpromp.BayesianProMP"
FORMAT_VERSION = 1
#: Largest model file read (bytes).
MAX_FILE_BYTES = 4 * 2**30
#: Largest basis matrix ``n_steps · n_basis`` (entries; 256 MiB in float64).
MAX_BASIS_ENTRIES = 2**25
#: Largest weight dimension ``d = n_basis · n_dims``.
MAX_WEIGHTS = 2**13
#: Largest stack of covariance matrices ``B · K · d²`` (entries; 1 GiB in float64).
MAX_COVARIANCE_ENTRIES = 2**27
_MAX_STEPS, _MAX_BASIS, _MAX_DIMS = 10**6, 10**4, 10**4
_MAX_HEADER_BYTES = 16 * 2**20

# safetensors dtype codes accepted per role, and their sizes in bytes
_FLOATS = {"F64": 8, "F32": 4}
_INTEGERS = {"I64": 8, "I32": 4}
_BOOLS = {"BOOL": 1}
_TORCH_DTYPES = {
    "F64": torch.float64,
    "F32": torch.float32,
    "I64": torch.int64,
    "I32": torch.int32,
    "BOOL": torch.bool,
}
_DENSE = ("bgmm.covariances_", "bgmm.covariance_cholesky_")
_LOW_RANK = ("bgmm.shift", "bgmm.factor", "bgmm.capacitance_cholesky")
_CONFIG_KEYS = (
    "blocks",
    "basis",
    "n_components",
    "covariance_prior",
    "mean_precision_prior",
    "random_state",
    "bgmm_options",
    "bgmm",
)


# ---------------------------------------------------------------------- writing
def save(model: BayesianProMP, path: str | os.PathLike) -> Path:
    """Write the fitted ``model`` to ``path`` (atomically; see the module docstring for the layout)."""
    from safetensors.torch import save as to_bytes

    from ._validation import as_float_tensor

    model._check_fitted()
    bgmm_config, bgmm_tensors = model.bgmm_.get_state()
    tensors = {f"bgmm.{k}": v.detach().cpu().contiguous() for k, v in bgmm_tensors.items()}
    tensors["weights"] = model.weights_.detach().cpu().contiguous()
    if getattr(model, "durations_", None) is not None:
        tensors["durations"] = model.durations_.detach().cpu().contiguous()
    tensors["basis.centers"] = model.basis.centers.detach().cpu().contiguous()
    if not isinstance(model.covariance_prior, (float, int, type(None))):
        tensors["covariance_prior"] = as_float_tensor(
            model.covariance_prior, "covariance_prior"
        ).contiguous()
    basis = model.basis
    config = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "blocks": list(model.blocks.items()),
        "basis": {
            "n_basis": basis.n_basis,
            "n_steps": basis.n_steps,
            "width": basis.width,
            "ridge": basis.ridge,
            "centers_kind": basis.centers_kind,
        },
        "n_components": model.n_components,
        "covariance_prior": model.covariance_prior
        if "covariance_prior" not in tensors
        else "tensor",
        "mean_precision_prior": model.mean_precision_prior,
        "random_state": model.random_state,
        "bgmm_options": model.bgmm_options,
        "bgmm": bgmm_config,
        "residual_variance": getattr(model, "residual_variance_", None),
    }
    path = Path(path)
    config_text = json.dumps(config)
    integrity = json.dumps(_integrity_record(config_text, tensors))
    with atomic_write(path, "wb") as handle:
        handle.write(to_bytes(tensors, metadata={"config": config_text, "integrity": integrity}))
    return path


# ---------------------------------------------------------------------- content hashes
def _sha256(*chunks: bytes) -> str:
    digest = hashlib.sha256()
    for chunk in chunks:
        digest.update(chunk)
    return digest.hexdigest()


def _tensor_hash(tensor: torch.Tensor) -> str:
    tensor = tensor.detach().cpu().contiguous()
    raw = (
        tensor.reshape(-1).view(torch.uint8)
        if tensor.numel()
        else torch.empty(0, dtype=torch.uint8)
    )
    return _sha256(f"{tensor.dtype}:{tuple(tensor.shape)}:".encode(), raw.numpy().tobytes())


def _config_fields(config: dict) -> dict[str, str]:
    """Hashes of every config field, one level deep (``"basis.width"``), so a mismatch is named."""
    out = {}
    for key, value in config.items():
        items = value.items() if isinstance(value, dict) else [(None, value)]
        for sub, item in items:
            out[key if sub is None else f"{key}.{sub}"] = _sha256(
                json.dumps(item, sort_keys=True).encode()
            )
    return out


def _integrity_record(config_text: str, tensors: Mapping[str, torch.Tensor]) -> dict:
    return {
        "algorithm": "sha256",
        "config": _config_fields(json.loads(config_text)),
        "tensors": {name: _tensor_hash(t) for name, t in sorted(tensors.items())},
    }


def _compare(path: Path, kind: str, stored: Mapping, now: Mapping) -> None:
    for name in sorted(set(stored) | set(now)):
        if stored.get(name) != now.get(name):
            what = (
                "is missing"
                if name not in now
                else ("was added" if name not in stored else "fails its content hash")
            )
            raise ValueError(
                f"{path}: {kind} {name!r} {what}; the file was damaged or edited after it was saved"
            )


# ---------------------------------------------------------------------- reading
class _Checker:
    """Raises ``ValueError("<path>: <entry> <problem>")``."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, entry: str, problem: str) -> NoReturn:
        raise ValueError(f"{self.path}: {entry} {problem}")

    def integer(self, entry: str, value: Any, low: int, high: int | None = None) -> int:
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or value < low
            or (high is not None and value > high)
        ):
            valid = f"in [{low}, {high}]" if high is not None else f">= {low}"
            self.fail(f"config field {entry!r}", f"must be an integer {valid}; got {value!r}")
        return value

    def number(
        self, entry: str, value: Any, low: float, open_low: bool = False, none: bool = False
    ) -> float | None:
        if none and value is None:
            return None
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value < low
            or (open_low and value == low)
        ):
            valid = f"a finite number {'>' if open_low else '>='} {low:g}" + (
                " or null" if none else ""
            )
            self.fail(f"config field {entry!r}", f"must be {valid}; got {value!r}")
        return float(value)

    def mapping(self, entry: str, value: Any) -> dict:
        if not isinstance(value, dict):
            self.fail(
                f"config field {entry!r}", f"must be a JSON object; got {type(value).__name__}"
            )
        return value


def _read_header(path: Path) -> tuple[dict, dict, int]:
    """The safetensors header ``(metadata, {name: info}, data start)``, bounded; nothing else read."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as handle:
            if size > MAX_FILE_BYTES:
                raise ValueError(
                    f"{path}: the file has {size} bytes, more than a model file may "
                    f"have ({MAX_FILE_BYTES}, torchpromp.model_file.MAX_FILE_BYTES)"
                )
            head = handle.read(8)
            n = int.from_bytes(head, "little") if len(head) == 8 else -1
            if n < 2 or n > min(_MAX_HEADER_BYTES, size - 8):
                raise ValueError(
                    f"{path} is not a saved BayesianProMP: truncated or not a safetensors "
                    f"file (header of {n} bytes in a file of {size})"
                )
            raw = handle.read(n)
    except FileNotFoundError:
        raise FileNotFoundError(f"no model file at {path}") from None
    except IsADirectoryError:
        raise ValueError(f"path {path} is a folder, not a model file") from None
    try:
        header = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"{path} is not a readable safetensors model file (its header is not JSON: {exc})"
        ) from exc
    if not isinstance(header, dict):
        raise ValueError(
            f"{path} is not a readable safetensors model file (its header is not an object)"
        )
    meta = header.pop("__metadata__", None) or {}
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise ValueError(f"{path}: the safetensors metadata must map names to strings")
    return meta, header, 8 + n


def _check_layout(path: Path, infos: dict, data_start: int) -> None:
    """Each tensor's header entry: a known dtype, a shape of sizes >= 0 and its exact byte range."""
    size = path.stat().st_size
    for name, info in infos.items():
        ok = (
            isinstance(info, dict)
            and info.get("dtype") in _TORCH_DTYPES
            and isinstance(info.get("shape"), list)
            and all(
                isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in info["shape"]
            )
            and isinstance(info.get("data_offsets"), list)
            and len(info["data_offsets"]) == 2
            and all(isinstance(o, int) and not isinstance(o, bool) for o in info["data_offsets"])
        )
        if not ok:
            raise ValueError(
                f"{path}: tensor {name!r} has a malformed header entry {info!r}; dtypes "
                f"{', '.join(_TORCH_DTYPES)} are read"
            )
        begin, end = info["data_offsets"]
        itemsize = {**_FLOATS, **_INTEGERS, **_BOOLS}[info["dtype"]]
        if not 0 <= begin <= end or end - begin != math.prod(info["shape"]) * itemsize:
            raise ValueError(
                f"{path}: tensor {name!r} has byte range {begin}..{end}, which does not "
                f"hold its {info['dtype']} shape {tuple(info['shape'])}"
            )
        if data_start + end > size:
            raise ValueError(
                f"{path} is truncated: tensor {name!r} ends at byte {data_start + end} of "
                f"a file of {size}"
            )


def _check_config(c: _Checker, config: dict) -> dict:
    """Types and ranges of the config; returns the sizes ``{"d", "n_basis", "dims"}``."""
    for key in _CONFIG_KEYS:
        if key not in config:
            c.fail(f"config field {key!r}", "is missing")
    blocks = config["blocks"]
    if (
        not isinstance(blocks, list)
        or not blocks
        or not all(
            isinstance(x, list)
            and len(x) == 2
            and isinstance(x[0], str)
            and isinstance(x[1], int)
            and not isinstance(x[1], bool)
            and 1 <= x[1] <= _MAX_DIMS
            for x in blocks
        )
    ):
        c.fail(
            "config field 'blocks'",
            f"must be a list of [name, size in [1, {_MAX_DIMS}]] pairs; got {blocks!r}",
        )
    if len({x[0] for x in blocks}) != len(blocks):
        c.fail("config field 'blocks'", f"repeats a block name: {[x[0] for x in blocks]}")
    b = c.mapping("basis", config["basis"])
    n_basis = c.integer("basis.n_basis", b.get("n_basis"), 1, _MAX_BASIS)
    n_steps = c.integer("basis.n_steps", b.get("n_steps"), 2, _MAX_STEPS)
    if n_basis * n_steps > MAX_BASIS_ENTRIES:
        c.fail(
            "config fields 'basis.n_basis' * 'basis.n_steps'",
            f"= {n_basis} * {n_steps} = {n_basis * n_steps} exceeds {MAX_BASIS_ENTRIES} entries of "
            "the basis matrix (torchpromp.model_file.MAX_BASIS_ENTRIES)",
        )
    c.number("basis.width", b.get("width"), 0.0, open_low=True)
    c.number("basis.ridge", b.get("ridge"), 0.0)
    if not isinstance(b.get("centers_kind", "custom"), str):
        c.fail(
            "config field 'basis.centers_kind'", f"must be a string; got {b.get('centers_kind')!r}"
        )
    dims = sum(x[1] for x in blocks)
    d = n_basis * dims
    if d > MAX_WEIGHTS:
        c.fail(
            "config fields 'basis.n_basis' * 'blocks'",
            f"give {n_basis} * {dims} = {d} weights, "
            f"more than {MAX_WEIGHTS} (torchpromp.model_file.MAX_WEIGHTS)",
        )
    n = config["n_components"]
    if n is not None and n != "bic":
        c.integer("n_components", n, 1)
    prior = config["covariance_prior"]
    if prior != "tensor":
        c.number("covariance_prior", prior, 0.0, open_low=True, none=True)
    c.number("mean_precision_prior", config["mean_precision_prior"], 0.0, open_low=True, none=True)
    if config["random_state"] is not None:
        c.integer("random_state", config["random_state"], 0)
    # optional: files written before it was stored have no residual variance
    c.number("residual_variance", config.get("residual_variance"), 0.0, none=True)
    options = c.mapping("bgmm_options", config["bgmm_options"])
    _check_bgmm_params(c, "bgmm_options", options)
    g = c.mapping("bgmm", config["bgmm"])
    for key in ("params", "batched", "priors", "lower_bounds"):
        if key not in g:
            c.fail(f"config field 'bgmm.{key}'", "is missing")
    params = c.mapping("bgmm.params", g["params"])
    _check_bgmm_params(c, "bgmm.params", params)
    c.integer("bgmm.params.n_components", params.get("n_components"), 1)
    if not isinstance(g["batched"], bool):
        c.fail("config field 'bgmm.batched'", f"must be true or false; got {g['batched']!r}")
    priors = c.mapping("bgmm.priors", g["priors"])
    for key in ("weight_concentration", "mean_precision", "degrees_of_freedom"):
        c.number(f"bgmm.priors.{key}", priors.get(key), 0.0, open_low=True)
    c.number("bgmm.priors.covariance", priors.get("covariance"), 0.0, open_low=True, none=True)
    bounds = g["lower_bounds"]
    if not isinstance(bounds, list) or not all(
        isinstance(h, list)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in h)
        for h in bounds
    ):
        c.fail("config field 'bgmm.lower_bounds'", "must be a list of lists of numbers")
    return {"d": d, "n_basis": n_basis}


def _check_bgmm_params(c: _Checker, entry: str, params: dict) -> None:
    """Names and simple types of BGMM hyper-parameters (the estimator validates the rest)."""
    from .bgmm import BayesianGMM

    known = BayesianGMM().get_params()
    for key, value in params.items():
        if key not in known:
            c.fail(
                f"config field {entry!r}",
                f"names {key!r}, not a BayesianGMM parameter ({', '.join(sorted(known))})",
            )
        if key in (
            "covariance_type",
            "init_params",
            "weight_concentration_prior_type",
        ) and not isinstance(value, str):
            c.fail(f"config field '{entry}.{key}'", f"must be a string; got {value!r}")
        if key in ("n_components", "max_iter", "n_init") and value is not None:
            c.integer(f"{entry}.{key}", value, 1)
        if key in ("tol", "reg_covar") and value is not None:
            c.number(f"{entry}.{key}", value, 0.0)


def _check_shapes(c: _Checker, config: dict, infos: dict, sizes: dict) -> None:
    """Every tensor's dtype, rank and shape against the config, from the header alone."""
    d, g = sizes["d"], config["bgmm"]
    shapes = {name: tuple(info["shape"]) for name, info in infos.items()}
    for name in ("weights", "basis.centers", "bgmm.means_"):
        if name not in shapes:
            c.fail(f"tensor {name!r}", "is missing")
    if shapes["basis.centers"] != (sizes["n_basis"],):
        c.fail(
            "tensor 'basis.centers'",
            f"has shape {shapes['basis.centers']}; config field "
            f"'basis.n_basis' = {sizes['n_basis']}",
        )
    weights = shapes["weights"]
    if len(weights) != 2 or weights[1] != d or weights[0] < 1:
        c.fail(
            "tensor 'weights'",
            f"has shape {weights}; expected (N, {d}) from the config's blocks and basis.n_basis",
        )
    means = shapes["bgmm.means_"]
    if len(means) != 3 or means[2] != d or not means[0] >= 1:
        c.fail(
            "tensor 'bgmm.means_'",
            f"has shape {means}; expected (B, K, {d}) from the config's blocks and basis.n_basis",
        )
    B, K = means[0], means[1]
    if K != g["params"]["n_components"]:
        c.fail(
            "tensor 'bgmm.means_'",
            f"holds {K} components; config field 'bgmm.params.n_components' "
            f"says {g['params']['n_components']}",
        )
    if not g["batched"] and B != 1:
        c.fail(
            "tensor 'bgmm.means_'", f"has a batch of {B} fits; config field 'bgmm.batched' is false"
        )
    if B * K * d * d > MAX_COVARIANCE_ENTRIES:
        c.fail(
            "tensor 'bgmm.means_'",
            f"asks for B * K * d^2 = {B} * {K} * {d}^2 covariance entries, more "
            f"than {MAX_COVARIANCE_ENTRIES} (torchpromp.model_file.MAX_COVARIANCE_ENTRIES)",
        )
    low_rank = "bgmm.factor" in shapes
    r = shapes["bgmm.factor"][2] if low_rank and len(shapes["bgmm.factor"]) == 4 else None
    expected: dict[str, tuple[tuple, dict]] = {
        "basis.centers": ((sizes["n_basis"],), _FLOATS),
        "bgmm.means_": (means, _FLOATS),
        "bgmm.weight_concentration_a": ((B, K), _FLOATS),
        "bgmm.mean_precision_": ((B, K), _FLOATS),
        "bgmm.degrees_of_freedom_": ((B, K), _FLOATS),
        "bgmm.mean_prior_": ((B, d), _FLOATS),
        "bgmm.lower_bound": ((B,), _FLOATS),
        "bgmm.n_iter": ((B,), _INTEGERS),
        "bgmm.converged": ((B,), _BOOLS),
    }
    if (
        g["params"].get("weight_concentration_prior_type", "dirichlet_process")
        == "dirichlet_process"
    ):
        expected["bgmm.weight_concentration_b"] = ((B, K), _FLOATS)
    if "covariance" in g["priors"]:  # files written before data-scaled priors
        if g["priors"]["covariance"] is None:
            expected["bgmm.covariance_prior_"] = ((B, d, d), _FLOATS)
    elif "bgmm.covariance_prior_scale" in shapes:  # priors c·I: one c per fit
        expected["bgmm.covariance_prior_scale"] = ((B,), _FLOATS)
    else:  # a matrix prior per fit
        expected["bgmm.covariance_prior_"] = ((B, d, d), _FLOATS)
    if low_rank:
        if r is None or r > d:
            c.fail(
                "tensor 'bgmm.factor'",
                f"has shape {shapes['bgmm.factor']}; expected ({B}, {K}, r, {d}) with r <= {d}",
            )
        expected.update(
            {
                "bgmm.shift": ((B, K), _FLOATS),
                "bgmm.factor": ((B, K, r, d), _FLOATS),
                "bgmm.capacitance_cholesky": ((B, K, r, r), _FLOATS),
            }
        )
    else:
        expected.update({name: ((B, K, d, d), _FLOATS) for name in _DENSE})
    expected["weights"] = (weights, _FLOATS)
    if "durations" in shapes:
        expected["durations"] = ((weights[0],), _FLOATS)
    if config["covariance_prior"] == "tensor":
        prior = shapes.get("covariance_prior", ())
        if not 1 <= len(prior) <= 2 or any(s != d for s in prior):
            c.fail(
                "tensor 'covariance_prior'",
                f"has shape {prior or 'none'}; expected ({d},) or ({d}, {d})",
            )
        expected["covariance_prior"] = (prior, _FLOATS)
    for name in sorted(set(shapes) - set(expected)):
        c.fail(f"tensor {name!r}", "is not part of the model format (unexpected for this config)")
    for name in sorted(set(expected) - set(shapes)):
        c.fail(f"tensor {name!r}", "is missing")
    float_codes = {
        infos[name]["dtype"] for name, (_, kinds) in expected.items() if kinds is _FLOATS
    }
    for name, (shape, kinds) in expected.items():
        code = infos[name]["dtype"]
        if code not in kinds:
            c.fail(f"tensor {name!r}", f"has dtype {code}; expected one of {', '.join(kinds)}")
        if shapes[name] != shape:
            c.fail(f"tensor {name!r}", f"has shape {shapes[name]}; expected {shape}")
    if len(float_codes) > 1:
        c.fail("tensors", f"mix floating dtypes {sorted(float_codes)}; a model has one")


def _check_values(c: _Checker, tensors: dict[str, torch.Tensor], d: int) -> None:
    """Finite values, and positivity where the predictive distribution needs it."""
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            c.fail(f"tensor {name!r}", "holds NaN or infinite values")
    for name in (
        "bgmm.weight_concentration_a",
        "bgmm.weight_concentration_b",
        "bgmm.mean_precision_",
        "bgmm.shift",
        "durations",
    ):
        if name in tensors and not (tensors[name] > 0).all():
            c.fail(
                f"tensor {name!r}",
                f"must be > 0 everywhere; its minimum is {tensors[name].min().item()!r}",
            )
    dof = tensors["bgmm.degrees_of_freedom_"]
    if not (dof > d - 1).all():
        c.fail(
            "tensor 'bgmm.degrees_of_freedom_'",
            f"must exceed d - 1 = {d - 1} (the predictive's degrees of "
            f"freedom are nu + 1 - d); its minimum is {dof.min().item()!r}",
        )
    for name in ("bgmm.covariance_cholesky_", "bgmm.capacitance_cholesky"):
        if (
            name in tensors
            and tensors[name].shape[-1]
            and not (tensors[name].diagonal(dim1=-2, dim2=-1) > 0).all()
        ):
            c.fail(f"tensor {name!r}", "must be a Cholesky factor with a positive diagonal")
    if (tensors["bgmm.n_iter"] < 0).any():
        c.fail("tensor 'bgmm.n_iter'", "must be >= 0")


def _read(path: str | os.PathLike) -> tuple[dict, dict[str, torch.Tensor]]:
    """The verified ``(config, tensors)`` of a model file (see the module docstring for the checks)."""
    from safetensors import safe_open

    path = Path(path)
    c = _Checker(path)
    meta, infos, data_start = _read_header(path)
    if "config" not in meta:
        raise ValueError(f"{path} is not a saved BayesianProMP (no config metadata)")
    try:
        config = json.loads(meta["config"])
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{path}: the config metadata is not valid JSON ({exc.msg} at character {exc.pos})"
        ) from exc
    if not isinstance(config, dict):
        raise ValueError(f"{path}: the config metadata must be a JSON object")  # noqa: TRY004
    if config.get("format") != FORMAT or config.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} has format {config.get('format')!r} v{config.get('version')}; "
            f"expected {FORMAT!r} v{FORMAT_VERSION}"
        )
    record = None
    if "integrity" in meta:
        try:
            record = json.loads(meta["integrity"])
            stored_config, stored_tensors = dict(record["config"]), dict(record["tensors"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: the integrity record is unreadable ({exc})") from exc
        _compare(path, "config field", stored_config, _config_fields(config))
    else:
        warnings.warn(
            f"{path} carries no content hash (written by an older torchpromp); loaded "
            "without an integrity check — save it again to add one",
            UserWarning,
            stacklevel=4,
        )
    sizes = _check_config(c, config)
    _check_layout(path, infos, data_start)
    _check_shapes(c, config, infos, sizes)
    try:
        with safe_open(str(path), framework="pt") as f:
            tensors = {name: f.get_tensor(name) for name in infos}
    except Exception as exc:  # safetensors raises its own SafetensorError / OSError types
        raise ValueError(
            f"{path} is not a readable safetensors model file (truncated or corrupt: {exc})"
        ) from exc
    if record is not None:
        _compare(path, "tensor", stored_tensors, {n: _tensor_hash(t) for n, t in tensors.items()})
    _check_values(c, tensors, sizes["d"])
    return config, tensors


def load(path: str | os.PathLike, cls: type[BayesianProMP]) -> BayesianProMP:
    """The ``cls`` model stored at ``path`` by :func:`save`, verified before anything is built."""
    from .basis import RBFBasis
    from .bgmm import BayesianGMM

    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike; got {type(path).__name__}")
    config, tensors = _read(path)
    b = config["basis"]
    try:
        basis = RBFBasis(
            b["n_basis"],
            b["n_steps"],
            centers=tensors["basis.centers"],
            width=b["width"],
            ridge=b["ridge"],
        )
        basis.centers_kind = b.get("centers_kind", "custom")
        cov_prior = (
            tensors["covariance_prior"]
            if config["covariance_prior"] == "tensor"
            else config["covariance_prior"]
        )
        model = cls(
            basis,
            blocks=dict(config["blocks"]),
            n_components=config["n_components"],
            covariance_prior=cov_prior,
            mean_precision_prior=config["mean_precision_prior"],
            random_state=config["random_state"],
            **config["bgmm_options"],
        )
        bgmm = BayesianGMM.from_state(
            config["bgmm"], {k[5:]: v for k, v in tensors.items() if k.startswith("bgmm.")}
        )
        model._set_fit(tensors["weights"], bgmm)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: the stored model is not valid ({exc})") from exc
    model.durations_ = tensors.get("durations")
    model.residual_variance_ = config.get("residual_variance")
    return model
