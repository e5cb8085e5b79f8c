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


def test_cli_help_and_errors_load_no_heavy_dependency():
    for argv in (["--help"], ["--version"], ["reproduce", "fig9"], ["reproduce", "--help"],
                 ["demo", "--iterations", "0"]):
        code = ("import sys\nfrom torchpromp.cli import app\n"
                f"try:\n    app({argv!r}, standalone_mode=False)\nexcept BaseException:\n    pass")
        assert _loaded_after(code) == [], argv


def test_every_public_name_resolves():
    for name in torchpromp.__all__:
        assert getattr(torchpromp, name) is not None, name
    assert torchpromp.RBFBasis.__module__ == "torchpromp.basis"
    assert torchpromp.BayesianGMM is torchpromp.bgmm.BayesianGMM
    assert torchpromp.distributions.StudentTMixture is torchpromp.StudentTMixture


def test_dir_lists_all_names():
    assert set(torchpromp.__all__) <= set(dir(torchpromp))
    assert {"RBFBasis", "BayesianGMM", "BayesianProMP", "distributions", "optim"} <= set(dir(torchpromp))


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        torchpromp.no_such_name  # noqa: B018
    assert not hasattr(torchpromp, "no_such_name")


def test_star_import_gives_the_public_names():
    namespace: dict = {}
    exec("from torchpromp import *", namespace)  # noqa: S102 - the point of the test
    assert namespace["RBFBasis"] is torchpromp.RBFBasis
