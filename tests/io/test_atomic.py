import os
import stat

import numpy as np
import pytest

from marvo.io.atomic import atomic_open, atomic_save_npz, atomic_write_text


def test_atomic_write_replaces_whole_file_and_uses_umask_permissions(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "first")
    atomic_write_text(target, "second")
    assert target.read_text() == "second"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask


def test_interrupted_write_leaves_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "kept")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write("partial")
            raise RuntimeError("interrupted")
    assert target.read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_npz_keeps_its_exact_name(tmp_path):
    target = tmp_path / "w.npz"
    atomic_save_npz(target, beta=np.ones(3))
    assert np.load(target)["beta"].tolist() == [1.0, 1.0, 1.0]
