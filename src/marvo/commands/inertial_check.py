"""The odometry's IMU, pressure and metric scale against ground truth (``eval.inertial_check``).

``python -m marvo.commands.inertial_check SEQ RUN [--window S] [--json F]`` prints the IMU factors' chi2 at the
true states, the depth factor's residual there, the path and speed over the truth's per window, and the tilt
against the accelerometer bias, as JSON lines.
"""
from __future__ import annotations

import argparse
import json
import sys


def _rounded(value):
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def main(argv=None) -> int:
    from marvo.eval.inertial_check import inertial_check
    from marvo.io.atomic import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m marvo.commands.inertial_check",
                                description="The odometry's IMU, pressure and metric scale against ground truth.")
    p.add_argument("sequence", help="a sequence whose ground truth holds velocities and biases (a generated dive)")
    p.add_argument("run", help="the `marvo run` output folder of that sequence")
    p.add_argument("--window", type=float, default=10.0, help="seconds per window of the path and speed ratios")
    p.add_argument("--json", help="also write the result here")
    a = p.parse_args(argv)
    res = inertial_check(a.sequence, a.run, a.window)
    for key, value in res.items():
        for row in (value if isinstance(value, list) else [value]):
            print(key, json.dumps(_rounded(row if isinstance(row, dict) else {key: row})))
    if a.json:
        atomic_write_text(a.json, json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
