"""Progress bars that keep ticking, streamed rows without ``None``, silenced C-level banners."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from torchpromp._progress import Progress, format_cell, format_table_row


def test_cells_never_print_none():
    assert format_cell(None, 5) == "    -"
    assert format_table_row([1, None, 0.123456], [3, 3, 8]) == "  1 |   - |   0.1235"
    assert "None" not in format_table_row([None] * 3, [6] * 3)


def test_rows_stream_and_bar_keeps_ticking(capsys):
    lines = []
    with Progress(total=2, desc="job", echo=lines.append, interval=0.05, plain=False) as bar:
        bar.row("first row")
        assert lines == ["first row"]  # printed at once, not at the end
        bar.stage("working")
        time.sleep(0.6)
        bar.advance(2)
    err = capsys.readouterr().err
    # the heartbeat redrew the bar while nothing advanced (elapsed time and ETA stay current)
    assert err.count("\r") >= 5, err
    assert "working" in err and "ETA" in err


def test_progress_writes_plain_lines_when_not_on_a_terminal(capsys):
    """A log file or a pipe gets one line per step and per new stage, never a \\r run."""
    lines = []
    with Progress(
        total=4, desc="job", unit="rep", echo=lines.append, interval=0.01, initial=1
    ) as bar:
        assert bar.plain  # capsys' stderr is no terminal
        bar.stage("working")
        bar.stage("working")  # the same stage again: no new line
        time.sleep(0.1)  # a heartbeat would redraw the bar here
        bar.advance()
        bar.row("a row")
        bar.stage("cost")
        bar.advance(2)
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b" not in err, err
    out = err.splitlines()
    assert out[0] == "job: working" and out[2] == "job: cost"
    assert out[1].startswith("job: 2/4 rep, ") and "elapsed, ETA" in out[1]
    assert out[3].startswith("job: 4/4 rep, ") and out[3].endswith("ETA 00:00")
    assert len(out) == 4 and lines == ["a row"]


class _Terminal:
    """A stream that says it is a terminal."""

    def __init__(self):
        self.text = []

    def write(self, text):
        self.text.append(text)

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_draws_a_bar_on_a_terminal():
    term = _Terminal()
    with Progress(total=2, desc="job", file=term, interval=10) as bar:
        assert not bar.plain
        bar.stage("working")
        bar.advance(2)
    text = "".join(term.text)
    assert "\r" in text and "2/2" in text and "job: working" not in text


def test_disabled_progress_still_prints_rows():
    lines = []
    with Progress(total=1, echo=lines.append, disable=True) as bar:
        bar.row("row")
    assert lines == ["row"]


def test_silenced_fds_hides_c_level_printf_even_when_buffered():
    code = textwrap.dedent("""
        import ctypes, os
        from torchpromp._quiet import silenced_fds
        print("before", flush=True)
        with silenced_fds(1):
            os.write(1, b"raw-banner\\n")
            ctypes.CDLL(None).printf(b"argv[0]=\\n")   # buffered by C stdio: stdout is a pipe
        print("after", flush=True)
    """)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.split() == ["before", "after"]


def test_demo_says_when_the_simulator_is_missing(monkeypatch):
    from torchpromp.experiments import demo

    monkeypatch.setitem(sys.modules, "pybullet", None)  # import pybullet -> ImportError
    said = []
    assert demo._simulator(said.append) is None
    assert "pybullet" in said[0] and "synthetic" in said[0] and "torchpromp[sim]" in said[0]
