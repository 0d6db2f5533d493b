"""``marvo run``: the odometry on a sequence (``odometry.pipeline.run_sequence``), then its evaluation."""
from __future__ import annotations

import logging


def run_command(sequence, out, matcher=None, no_imu=False, no_pressure=False, no_pgo=False, no_vision=False, viz=False,
                calibration=(), time_offset=None, config=None, weights=None) -> int:
    """CLI handler of ``marvo run``: ``--config`` settings, with the flags given on the command line over them."""
    from dataclasses import replace

    from marvo.eval.report import run_with_report
    from marvo.eval.trajectory import format_metrics
    from marvo.odometry.config import OdometryConfig, read_config

    logging.basicConfig(level=logging.INFO, format="marvo: %(levelname)s: %(message)s")
    cfg = read_config(config) if config is not None else None
    if weights is not None:
        cfg = cfg or OdometryConfig()
        cfg = replace(cfg, learned=replace(cfg.learned, weights=str(weights)))
    summary = run_with_report(sequence, out, matcher=matcher, use_imu=False if no_imu else None,
                              use_pressure=False if no_pressure else None, use_pgo=False if no_pgo else None,
                              use_vision=False if no_vision else None,
                              viz=viz, calibration=calibration or (), time_offset_s=time_offset, config=cfg)
    msg = (f"{summary['frames']} frames, {summary['keyframes']} keyframes, {summary['loops']} loops, "
           f"real-time factor {summary['real_time_factor']:.2f}, back end p95 {summary['backend_ms_p95']:.1f} ms")
    if "metrics" in summary:
        msg += f"; {format_metrics(summary['metrics'])}"
    print(f"marvo run: {msg}; outputs in {out}")
    return 0
