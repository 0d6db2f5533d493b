"""``marvo synth dive`` and ``marvo synth underwater``: the simulator (``sim.dive``) and the RGB-D conversion
(``sim.syreanet``) on the command line."""
from __future__ import annotations


def dive_command(out, **options) -> int:
    """CLI handler of ``marvo synth dive``: every flag is one of ``synth_dive``'s options, with its default."""
    from marvo.sim.dive import synth_dive

    synth_dive(out, **options)
    return 0


def underwater_command(input, out, water=None, seed=0, depth_scale=None, intrinsics=None) -> int:
    """CLI handler of ``marvo synth underwater``."""
    from marvo.sim.syreanet import synth_underwater

    synth_underwater(input, out, water=water, seed=seed, depth_scale=depth_scale, intrinsics=intrinsics)
    return 0
