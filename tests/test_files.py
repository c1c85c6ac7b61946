"""jaxmanip.io.files.atomic_open: all or nothing, the usual file mode, one-line errors."""

import os
import stat

import pytest

from jaxmanip.errors import JaxmanipError, PlanFileError
from jaxmanip.io.files import atomic_open


def test_writes_with_the_usual_mode_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    with atomic_open(path, "w") as f:
        f.write("{}")
    assert path.read_text() == "{}"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_a_failure_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    path = tmp_path / "plan.npz"
    path.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(path) as f:
            f.write(b"half")
            raise KeyboardInterrupt  # an interrupted write
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.npz"]


def test_errors_name_the_path(tmp_path):
    missing = tmp_path / "no" / "x.npz"
    with pytest.raises(PlanFileError, match=f"^{missing}: folder .* does not exist$"):
        with atomic_open(missing, error=PlanFileError):
            pass
    with pytest.raises(JaxmanipError, match="cannot write"):
        with atomic_open(tmp_path, "w") as f:  # the destination is a folder: replace fails
            f.write("x")
    assert [p.name for p in tmp_path.iterdir()] == []
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "y", "a"):
            pass
