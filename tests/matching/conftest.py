"""Shared fixtures: small pairs with exact geometry, tiny models; one torch thread (the CPU is shared)."""
import numpy as np
import pytest
import torch

torch.set_num_threads(1)

SIZE = (128, 96)  # W, H: a 16 x 12 coarse grid keeps every test fast


@pytest.fixture(scope="session")
def planar_pairs():
    from marvo.matching.pairs import PlanarPairSource

    src = PlanarPairSource(SIZE, seed=5, water_types=("II", "3C"))
    return [src.sample() for _ in range(2)]


@pytest.fixture
def tiny_conf():
    from marvo.matching.presets import build_config

    return build_config("tiny", "marvo", image_size=SIZE)


def seeded(seed=0):
    torch.manual_seed(seed)
    np.random.seed(seed)
