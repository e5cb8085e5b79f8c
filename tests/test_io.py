import codecs
import errno
import os

import pytest

from torchpromp._io import atomic_write


def test_atomic_write_replaces_whole_file(tmp_path):
    path = tmp_path / "sub" / "table.csv"
    with atomic_write(path) as fh:
        fh.write("a,b\n")
    assert path.read_text() == "a,b\n"
    assert oct(path.stat().st_mode & 0o777) == "0o644"


def test_failed_write_keeps_old_content_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "model.bin"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_write(path, "wb") as fh:
            fh.write(b"half")
            raise RuntimeError("interrupted")
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.bin"]


def full_disk(code: int = errno.EFBIG):
    """A stand-in for ``os.fsync`` on a full disk (or over the file-size limit)."""

    def fsync(fd):
        raise OSError(code, os.strerror(code))

    return fsync


@pytest.mark.parametrize("code", [errno.EFBIG, errno.ENOSPC])
def test_full_disk_names_the_file_and_keeps_the_old_content(tmp_path, monkeypatch, code):
    path = tmp_path / "table.csv"
    path.write_text("old")
    monkeypatch.setattr(os, "fsync", full_disk(code))
    with pytest.raises(OSError, match=rf"\[Errno {code}\] {os.strerror(code)}: '{path}'") as info:
        with atomic_write(path) as fh:
            fh.write("new")
    assert info.value.errno == code and info.value.filename == str(path)
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


def test_error_that_names_its_own_file_is_left_alone(tmp_path):
    with pytest.raises(FileNotFoundError, match="elsewhere"):
        with atomic_write(tmp_path / "x.txt") as fh:
            open(tmp_path / "elsewhere" / "y")  # noqa: SIM115 - an unrelated error inside the block
            fh.write("never")


def test_csv_with_a_byte_order_mark_is_read(tmp_path):
    """Spreadsheet programs start UTF-8 CSVs with a byte-order mark; the header must still parse."""
    from torchpromp.demos import load_csv

    path = tmp_path / "excel.csv"
    path.write_bytes(codecs.BOM_UTF8 + "time,arm.0,arm.1\r\n0,1.5,-2\r\n0.5,2,3e-1\r\n".encode())
    times, values, columns = load_csv(path)
    assert columns == ["arm.0", "arm.1"]
    assert times.tolist() == [0.0, 0.5] and values.tolist() == [[1.5, -2.0], [2.0, 0.3]]


def test_csv_folder_is_written_as_utf8(tmp_path):
    import numpy as np

    from torchpromp import demos as dm

    demos = dm.Demonstrations([np.zeros((2, 1))], [np.array([0.0, 1.0])], ["bras.é"], {"bras": 1})
    (path,) = dm.save_csv_folder(tmp_path, demos)
    assert path.read_bytes().startswith("time,bras.é\r\n".encode("utf-8"))
    assert dm.load_csv_folder(tmp_path, blocks={"bras": 1}).columns == ["bras.é"]


@pytest.mark.slow
def test_cli_output_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from torchpromp.cli import app

    monkeypatch.setattr(os, "fsync", full_disk())
    result = CliRunner().invoke(app, ["reproduce", "fig1", "--quick", "--out", str(tmp_path)])
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2, result.output
    assert lines[-1] == f"torchpromp: error: File too large: {tmp_path / 'fig1.png'}"
    assert not list(tmp_path.iterdir())  # no half-written picture or temporary file left


def test_figure_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchpromp._io import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    assert save_figure(fig, tmp_path / "ok.png").read_bytes().startswith(b"\x89PNG")
    monkeypatch.setattr(os, "fsync", full_disk())
    with pytest.raises(OSError, match=r"File too large: '.*plot\.png'"):
        save_figure(fig, tmp_path / "plot.png")
    plt.close(fig)
    assert [p.name for p in tmp_path.iterdir()] == ["ok.png"]


def test_odd_csv_in_a_folder_is_blamed_whatever_its_name(tmp_path):
    """A bad file that sorts first must not make the good files look wrong."""
    from torchpromp.demos import load_csv_folder

    good = "time,arm.0,arm.1\n0,1,2\n1,2,3\n"
    (tmp_path / "demo_000.csv").write_text(good)
    (tmp_path / "demo_001.csv").write_text(good)
    (tmp_path / "0_stray.csv").write_text("time,x\n0,1\n1,2\n")
    with pytest.raises(
        ValueError,
        match=r"0_stray.csv, line 1: columns \['x'\] differ from demo_000.csv, "
        r"demo_001.csv \(\['arm.0', 'arm.1'\]\)",
    ):
        load_csv_folder(tmp_path)
    (tmp_path / "0_stray.csv").unlink()
    assert load_csv_folder(tmp_path).names == ["demo_000.csv", "demo_001.csv"]
