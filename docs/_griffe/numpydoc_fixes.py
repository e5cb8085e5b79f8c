"""Griffe extension for the API reference: two numpydoc habits of the code base that griffe
renders wrongly, fixed in the docstring text before it is parsed.

1. A parameter entry naming several parameters (``n_std, min_std_ratio:``) gets the annotation
   and default of the *first* name for every name; such an entry is split into one entry per
   name (same description), so each row takes its own annotation and default from the signature.
2. An attribute entry written on one line (``value: acquisition value at the query``) shows its
   description in the *type* column; the text after the colon is kept as the type only when it
   is a shape (``(2, 2)``, possibly followed by a description) or a single word (``float``).
3. Sphinx roles (``:func:`maximize```, ``:class:`~torchpromp.basis.RBFBasis```) are shown
   literally; they become inline code (the last component when the target starts with ``~``).
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|data|attr|exc|obj):`(~?)([^`]+)`")
_SECTION = re.compile(r"^(?P<title>[A-Z][A-Za-z ]+)\n-{3,}$")
_COMBINED = re.compile(r"^(?P<indent>\s*)(?P<names>[\w*]+(?:, [\w*]+)+)\s*:\s*$")
_PARAMETER_SECTIONS = {"Parameters", "Other Parameters"}
_INLINE = re.compile(r"^(?P<indent>\s*)(?P<name>[\w*]+(?:, [\w*]+)*)\s*:\s+(?P<text>\S.*)$")


def _role(match: re.Match) -> str:
    target = match.group(2)
    return f"``{target.rsplit('.', 1)[-1] if match.group(1) else target}``"


def _shape_prefix(text: str) -> int:
    """Length of a leading balanced ``( … )`` in ``text`` (0 if none)."""
    if not text.startswith("("):
        return 0
    depth = 0
    for i, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if depth == 0:
            return i + 1
    return 0


def _fix_attributes(text: str) -> str:
    lines = text.split("\n")
    out: list[str] = []
    section = None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and _SECTION.match(f"{line.strip()}\n{lines[i + 1].strip()}"):
            section = line.strip()
        entry = _INLINE.match(line) if section == "Attributes" else None
        if entry is None:
            out.append(line)
            continue
        indent, rest = entry.group("indent"), entry.group("text")
        cut = _shape_prefix(rest)
        kind, description = (rest[:cut], rest[cut:].strip()) if cut else (
            (rest, "") if " " not in rest.strip() else ("", rest))
        out.append(f"{indent}{entry.group('name')}:{' ' + kind if kind else ''}")
        if description:
            out.append(f"{indent}    {description}")
    return "\n".join(out)


def _split_combined(text: str, names_in_signature: set[str]) -> str:
    lines = text.split("\n")
    out: list[str] = []
    section = None
    i = 0
    while i < len(lines):
        if i + 1 < len(lines):
            header = _SECTION.match(f"{lines[i].strip()}\n{lines[i + 1].strip()}")
            if header:
                section = header.group("title")
                out += lines[i:i + 2]
                i += 2
                continue
        combined = _COMBINED.match(lines[i]) if section in _PARAMETER_SECTIONS else None
        names = combined.group("names").split(", ") if combined else []
        if combined and all(n.lstrip("*") in names_in_signature for n in names):
            indent = len(combined.group("indent"))
            j = i + 1
            while j < len(lines) and (not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent):
                j += 1
            body = lines[i + 1:j]
            while body and not body[-1].strip():
                body.pop()
            for name in names:
                out.append(f"{combined.group('indent')}{name}:")
                out += body
            out += lines[i + 1 + len(body):j]
            i = j
            continue
        out.append(lines[i])
        i += 1
    return "\n".join(out)


class NumpydocFixes(griffe.Extension):
    """Rewrite docstrings of every loaded object (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        self._visit(pkg, set())

    def _visit(self, obj, seen: set[int]) -> None:
        if id(obj) in seen or obj.is_alias:
            return
        seen.add(id(obj))
        if obj.docstring is not None:
            text = _fix_attributes(_ROLE.sub(_role, obj.docstring.value))
            if obj.is_function or obj.is_class:
                params = obj.parameters if obj.is_function else _init_parameters(obj)
                text = _split_combined(text, {p.name for p in params})
            obj.docstring.value = text
        for member in obj.members.values():
            self._visit(member, seen)


def _init_parameters(cls) -> list:
    init = cls.members.get("__init__")
    return list(init.parameters) if init is not None and not init.is_alias and init.is_function else []
