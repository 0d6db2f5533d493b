"""Fixtures of the pgo tests: one torch thread, small graphs."""
import numpy as np
import pytest
import torch

from pgo_testdata import chain_graph

torch.set_num_threads(1)


@pytest.fixture
def square_graph():
    """(graph, truth): 8 poses walking a square, with a loop closure."""
    return chain_graph(np.repeat([0.0, np.pi / 2, np.pi, -np.pi / 2], 2))
