"""Shared fixtures for the simulator tests: one small generated dive per test worker."""
from __future__ import annotations

import pytest
import torch

torch.set_num_threads(1)

#: small enough to render in a few seconds on a loaded CPU, long enough to move several frames
DIVE_ARGS = dict(seconds=3.0, seed=3, water="IB", trajectory="loop", resolution=(96, 72), rate=5.0, camera="down")


@pytest.fixture(scope="session")
def dive_args():
    return dict(DIVE_ARGS)


@pytest.fixture(scope="session")
def small_dive(tmp_path_factory):
    from marvo.sim.dive import synth_dive

    out = tmp_path_factory.mktemp("dive") / "seq"
    synth_dive(out, progress=False, **DIVE_ARGS)
    return out


@pytest.fixture(scope="session")
def scene():
    from marvo.sim.scene import Seafloor

    return Seafloor(5)

