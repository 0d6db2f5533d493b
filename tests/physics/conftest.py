"""Physics test setup: one torch thread (the CPU is shared); the formation suite runs on every device."""
import pytest
import torch

torch.set_num_threads(1)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    """CPU always; CUDA as well when one is present (the same tests, kornia-style)."""
    return torch.device(request.param)
