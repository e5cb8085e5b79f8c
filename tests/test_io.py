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
