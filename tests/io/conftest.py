"""Fixtures of the io tests."""
import pytest

from io_testdata import small_sequence_data, write_small_sequence


@pytest.fixture
def small_sequence(tmp_path):
    """``(root, data)`` of a 4-frame 32x24 sequence in our layout with every sensor."""
    data = small_sequence_data()
    return write_small_sequence(tmp_path / "seq", data), data
