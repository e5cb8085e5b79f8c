"""The README's setup commands (its python block runs in tests/test_docs_code.py)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_starts_with_the_two_setup_commands():
    text = README.read_text()
    first_block = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    commands = [line for line in first_block.splitlines() if line and not line.startswith("#")]
    assert len(commands) == 2
    assert "torch==2.13.0" in commands[0] and "torchpromp demo" in commands[0]
    assert "torch==2.13.0" in commands[1] and "pytest" in commands[1]
    ci = (README.parent / ".ci" / "run").read_text()
    test_command = commands[1].split("&& ")[-1].strip()
    assert test_command in ci
