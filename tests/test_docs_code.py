"""The documentation runs as copied: every ```python block of README.md and docs/*.md, and every
Examples section (doctest) of the package's docstrings.

Each page runs in a fresh Python process, in an empty folder, its blocks in order in one shared
namespace, so a page must define (or write) everything it uses. A traceback points at the page's
own line. Marks, written in the page's Markdown source:

- ``<!-- docs-test: sim -->`` (a line of its own, anywhere on the page): the page needs the simulator (pybullet);
  ``<!-- docs-test: sim slow -->``: and takes more than a few seconds (run with ``-m slow``).
- ``<!-- skip: reason -->`` on the line before a ```python fence: that block is not run (for
  sketches that name the reader's own code); used sparingly.
"""

from __future__ import annotations

import doctest
import importlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PAGE_MARK = re.compile(
    r"^<!--\s*docs-test:\s*(?P<marks>[^>]*?)\s*-->\s*$", re.M
)  # a line of its own
SKIP = re.compile(r"<!--\s*skip:\s*(?P<reason>[^>]*?)\s*-->\s*$")
FENCE = re.compile(r"^(?P<indent>\s*)```python\s*$")  # indented inside a list or an admonition too
KNOWN_MARKS = {"sim", "slow"}
TIMEOUT_S = {False: 120, True: 900}  # per page: default, slow

_RUNNER = """
import json, sys
ns = {"__name__": "__main__"}
for block in json.load(sys.stdin):
    code = "\\n" * (block["line"] - 1) + block["code"]  # tracebacks name the page's own lines
    exec(compile(code, block["path"], "exec"), ns)
"""


def python_blocks(path: Path) -> list[dict]:
    """The ```python blocks of a page: ``line`` (1-based, of the first code line), ``code`` and
    ``skip`` (the reason of a ``<!-- skip: … -->`` on the line before, or None)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks, i = [], 0
    while i < len(lines):
        fence = FENCE.match(lines[i])
        if fence:
            start = i + 1
            end = next(j for j in range(start, len(lines)) if lines[j].strip().startswith("```"))
            code = textwrap.dedent("\n".join(lines[start:end]))
            before = lines[i - 1] if i > 0 else ""
            skip = SKIP.match(before.strip())
            blocks.append(
                {
                    "line": start + 1,
                    "code": code + "\n",
                    "skip": skip.group("reason") if skip else None,
                }
            )
            i = end
        i += 1
    return blocks


def page_marks(path: Path) -> set[str]:
    marks = set()
    for match in PAGE_MARK.finditer(path.read_text(encoding="utf-8")):
        marks |= set(match.group("marks").split())
    return marks


def _page_params():
    params = []
    for path in PAGES:
        if not python_blocks(path):
            continue
        marks = page_marks(path)
        pytest_marks = [getattr(pytest.mark, m) for m in sorted(marks & KNOWN_MARKS)]
        params.append(pytest.param(path, marks=pytest_marks, id=str(path.relative_to(ROOT))))
    return params


def test_page_marks_are_known_and_skips_give_a_reason():
    for path in PAGES:
        assert page_marks(path) <= KNOWN_MARKS, f"{path}: unknown docs-test mark"
        for block in python_blocks(path):
            if block["skip"] is not None:
                assert block["skip"], f"{path}:{block['line']}: a skipped block must say why"
        text = path.read_text(encoding="utf-8")
        # a skip mark must sit right above a python fence, or it silently skips nothing
        marked = sum(bool(SKIP.match(line.strip())) for line in text.splitlines())
        assert marked == sum(b["skip"] is not None for b in python_blocks(path)), path


def test_blocks_marks_and_skips_are_parsed(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "<!-- docs-test: sim slow -->\n# A page\n\n```python\nx = 1\n```\n\n"
        "Mentioned in prose, not a mark: `<!-- docs-test: nope -->`.\n\n"
        "<!-- skip: needs your robot -->\n```python\nrobot.move()\n```\n\n"
        "```bash\nls\n```\n\n```python\ny = x + 1\n```\n\n"
        "!!! note\n    ```python\n    z = 2\n        # indented\n    ```\n"
    )
    blocks = python_blocks(page)
    assert [(b["line"], b["code"], b["skip"]) for b in blocks] == [
        (5, "x = 1\n", None),
        (12, "robot.move()\n", "needs your robot"),
        (20, "y = x + 1\n", None),
        (25, "z = 2\n    # indented\n", None),
    ]
    assert page_marks(page) == {"sim", "slow"}


def test_pages_with_code_are_found():
    found = {p.id for p in _page_params()}
    assert {"README.md", "docs/index.md", "docs/your_data.md", "docs/your_own_task.md"} <= found


@pytest.mark.parametrize("page", _page_params())
def test_page_runs_as_copied(page: Path, tmp_path):
    marks = page_marks(page)
    if "sim" in marks:
        pytest.importorskip("pybullet")
        pytest.importorskip("pytorch_kinematics")
    blocks = [
        {"path": str(page), "line": b["line"], "code": b["code"]}
        for b in python_blocks(page)
        if b["skip"] is None
    ]
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER],
        input=json.dumps(blocks),
        text=True,
        capture_output=True,
        cwd=tmp_path,
        env=env,
        timeout=TIMEOUT_S["slow" in marks],
    )
    assert proc.returncode == 0, f"{page.name} failed:\n{proc.stderr[-6000:]}"


# ------------------------------------------------------------------------------ docstring examples


def _modules_with_examples() -> list[str]:
    """Modules of the package whose docstrings hold ``>>>`` examples (found without importing)."""
    names = []
    for path in sorted((ROOT / "torchpromp").rglob("*.py")):
        if ">>> " in path.read_text(encoding="utf-8"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


_SIM_MODULES = ("torchpromp.sim",)


def _example_params():
    return [
        pytest.param(
            name, marks=[pytest.mark.sim] if name.startswith(_SIM_MODULES) else [], id=name
        )
        for name in _modules_with_examples()
    ]


def test_examples_are_numpydoc_examples_sections():
    """An "Example" (singular) heading is not a numpydoc section: mkdocstrings then renders the
    ``>>>`` lines as nested block quotes instead of code."""
    for path in sorted((ROOT / "torchpromp").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        assert not re.search(r"^\s*Example\n\s*-+\n", text, re.M), f"{path}: use 'Examples'"


@pytest.mark.parametrize("module", _example_params())
def test_docstring_examples_run(module: str, tmp_path, monkeypatch):
    if module.startswith(_SIM_MODULES):
        pytest.importorskip("pybullet")
        pytest.importorskip("pytorch_kinematics")
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    mod = importlib.import_module(module)
    tests = doctest.DocTestFinder(exclude_empty=True).find(mod, module, globs={})
    tests = [t for t in tests if t.examples and t.name.startswith(module)]
    assert tests, f"{module} has '>>> ' lines but no doctest was found"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        runner.run(test, out=lambda text: sys.stdout.write(text))
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {module} failed"
