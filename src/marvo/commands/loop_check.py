"""Loop closures against ground truth (``eval.loop_check``).

``python -m marvo.commands.loop_check SEQ [PAIRS]`` matches PAIRS (default 8) random true revisits of a dive
with ORB at three ratio bounds and prints the matches, inliers and direction error of each;
``python -m marvo.commands.loop_check SEQ --run RUN`` prints each loop edge of a ``marvo run`` folder against
the ground truth; ``python -m marvo.commands.loop_check SEQ --replay RUN --out OUT [--config FILE]`` runs the
loop search and the pose-graph optimisation again on the keyframes of a ``marvo run ... --no-pgo`` folder, with
the settings of FILE (as ``marvo run --config``), and prints ATE, loops, precision and recall;
``python -m marvo.commands.loop_check SEQ --candidates RUN [--config FILE]`` matches and verifies every loop
candidate of a run's keyframes that truly shares 20 % of the view, and prints the share of its matches within
3 px of the truth.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from marvo.eval.loop_check import loop_edge_errors, revisit_check

    p = argparse.ArgumentParser(prog="python -m marvo.commands.loop_check", description=__doc__.splitlines()[0])
    p.add_argument("sequence", help="a generated dive (with ground truth)")
    p.add_argument("pairs", nargs="?", type=int, default=8, help="revisits to match (default 8; without --run)")
    p.add_argument("--run", default=None, help="a `marvo run` output folder: check its loop edges")
    p.add_argument("--replay", default=None, help="a `marvo run --no-pgo` output folder: close its loops again")
    p.add_argument("--out", default=None, help="with --replay: the folder for the replayed keyframes and pose graphs")
    p.add_argument("--candidates", default=None, help="a `marvo run` output folder: match and verify every loop "
                   "candidate of its keyframes that truly shares 20 %% of the view, against the truth")
    p.add_argument("--config", default=None, help="with --replay or --candidates: odometry settings (YAML, as marvo run --config)")
    a = p.parse_args(argv)
    if a.candidates is not None:
        from marvo.errors import MarvoError
        from marvo.eval.loop_check import candidate_check
        from marvo.odometry.config import read_config

        try:
            rows = candidate_check(a.sequence, a.candidates, read_config(a.config) if a.config else None)
        except MarvoError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        fmt = lambda v: "n/a" if v is None else f"{100 * v:.0f} %"  # noqa: E731
        for r in rows:
            print(f"candidate {r['keyframes']}: covisibility {r['covisibility']:.2f}, predicted {fmt(r['predicted_share'])}, "
                  f"{r['matches']} matches, {fmt(r['within_3px'])} within 3 px, {'verified' if r['verified'] else 'refused'}")
        shares = [r["within_3px"] for r in rows if r["within_3px"] is not None]
        if shares:
            q = np.percentile(shares, [10, 50, 90])
            print(f"{len(rows)} candidates: {sum(r['verified'] for r in rows)} verified; matches within 3 px: median "
                  f"{100 * q[1]:.0f} %, 10th-90th percentile {100 * q[0]:.0f}-{100 * q[2]:.0f} %")
        return 0
    if a.replay is not None:
        from marvo.errors import MarvoError
        from marvo.eval.loop_check import replay_loops
        from marvo.odometry.config import read_config

        try:
            if a.out is None:
                raise MarvoError("--replay needs --out OUT, the folder for the replayed keyframes and pose graphs")
            r = replay_loops(a.sequence, a.replay, a.out, read_config(a.config) if a.config else None)
        except MarvoError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"SE(3) ATE {r['ate_se3_before_m']:.4f} -> {r['ate_se3_after_m']:.4f} m over {r['path_m']:.1f} m; "
              f"loops {r['loops']} kept, {r['dropped']} dropped; precision {r['precision']}, recall {r['recall']} of "
              f"{r['true_revisits']} revisits; loop search {r['loops_s']:.0f} s, PGO {r['pgo_s']:.0f} s ({r['winner']})")
        return 0
    if a.run is not None:
        for r in loop_edge_errors(a.sequence, a.run):
            direction = "n/a" if r["direction_error_deg"] is None else f"{r['direction_error_deg']:.2f} deg"
            covis = "n/a" if r["covisibility"] is None else f"{100 * r['covisibility']:.0f} %"
            print(f"loop {r['keyframes']}: rotation error {r['rotation_error_deg']:.2f} deg, "
                  f"translation error {r['translation_error_m']:.3f} m, direction error {direction}, covisibility {covis}")
        return 0
    for r in revisit_check(a.sequence, a.pairs):
        cells = "  ".join(f"ratio {k}: {v[0]} matches, {v[1]} inliers, dir err "
                          f"{'n/a' if v[2] is None else f'{v[2]:.1f}'} deg" for k, v in r.items() if isinstance(k, float))
        print(f"frames {r['frames']} {r['distance_m']:.2f} m apart: {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
