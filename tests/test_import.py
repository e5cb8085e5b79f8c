"""``import torchpromp`` and the CLI's ``--help`` stay cheap: names load lazily (PEP 562)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import torchpromp

HEAVY = ("torch", "sklearn", "matplotlib", "pybullet", "botorch", "scipy", "hyperopt")


def _loaded_after(code: str) -> list[str]:
    """Heavy top-level modules in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_loads_no_heavy_dependency():
    assert _loaded_after("import torchpromp; torchpromp.__version__; dir(torchpromp)") == []


def test_a_first_fit_and_via_point_load_only_torch_and_scikit_learn():
    """Cold start: a fit imports torch and scikit-learn (its k-means initialisation, with scipy
    underneath), a via point nothing more; no BoTorch, matplotlib, pybullet or hyperopt."""
    code = (
        "import numpy as np, torchpromp as tp\n"
        "t = np.linspace(0, 1, 30)\n"
        "D = [np.stack([a * t, np.sin(3 * t) + a], -1) for a in (0.1, 0.5, 0.9, 1.3)]\n"
        "m = tp.BayesianProMP(tp.RBFBasis(6, 30), blocks={'q': 2}, n_components=1).fit(D)\n"
        "m.condition_on_via_points([tp.ViaPoint('q', [0.2, 0.4], phase=0.5)]).mean_trajectory([0.2, 0.8])"
    )
    assert _loaded_after(code) == ["scipy", "sklearn", "torch"]


def test_cli_help_and_errors_load_no_heavy_dependency():
    for argv in (
        ["--help"],
        ["--version"],
        ["reproduce", "fig9"],
        ["reproduce", "--help"],
        ["demo", "--iterations", "0"],
    ):
        code = (
            "import sys\nfrom torchpromp.cli import app\n"
            f"try:\n    app({argv!r}, standalone_mode=False)\nexcept BaseException:\n    pass"
        )
        assert _loaded_after(code) == [], argv


def test_every_public_name_resolves():
    for name in torchpromp.__all__:
        assert getattr(torchpromp, name) is not None, name
    assert torchpromp.RBFBasis.__module__ == "torchpromp.basis"
    assert torchpromp.BayesianGMM is torchpromp.bgmm.BayesianGMM
    assert torchpromp.distributions.StudentTMixture is torchpromp.StudentTMixture


def test_dir_lists_all_names():
    assert set(torchpromp.__all__) <= set(dir(torchpromp))
    assert {"RBFBasis", "BayesianGMM", "BayesianProMP", "distributions", "optim"} <= set(
        dir(torchpromp)
    )


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        torchpromp.no_such_name  # noqa: B018
    assert not hasattr(torchpromp, "no_such_name")


def test_star_import_gives_the_public_names():
    namespace: dict = {}
    exec("from torchpromp import *", namespace)  # noqa: S102 - the point of the test
    assert namespace["RBFBasis"] is torchpromp.RBFBasis
