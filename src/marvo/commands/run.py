"""``marvo run``: the odometry on a sequence (``odometry.pipeline.run_sequence``), then its evaluation."""
from __future__ import annotations

import logging


def run_command(sequence, out, matcher=None, no_imu=False, no_pressure=False, no_pgo=False, viz=False,
                calibration=(), time_offset=None, config=None, weights=None) -> int:
    """CLI handler of ``marvo run``: ``--config`` settings, with the flags given on the command line over them."""
    from marvo.eval.report import run_report
    from marvo.eval.trajectory import format_metrics
    from marvo.odometry.config import read_config
    from marvo.odometry.pipeline import run_sequence

    logging.basicConfig(level=logging.INFO, format="marvo: %(levelname)s: %(message)s")
    from dataclasses import replace

    from marvo.odometry.config import OdometryConfig

    cfg = read_config(config) if config is not None else None
    if weights is not None:
        cfg = cfg or OdometryConfig()
        cfg = replace(cfg, learned=replace(cfg.learned, weights=str(weights)))
    summary = run_sequence(sequence, out, matcher=matcher, use_imu=False if no_imu else None,
                           use_pressure=False if no_pressure else None, use_pgo=False if no_pgo else None, viz=viz,
                           calibration=calibration or (), time_offset_s=time_offset, config=cfg, report=run_report)
    msg = (f"{summary['frames']} frames, {summary['keyframes']} keyframes, {summary['loops']} loops, "
           f"real-time factor {summary['real_time_factor']:.2f}, back end p95 {summary['backend_ms_p95']:.1f} ms")
    if "metrics" in summary:
        msg += f"; {format_metrics(summary['metrics'])}"
    print(f"marvo run: {msg}; outputs in {out}")
    return 0
