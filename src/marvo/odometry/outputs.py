"""Turning keyframe estimates into the run's files: a camera pose for every frame, keyframes, the log."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from marvo.io.atomic import atomic_open
from marvo.io.trajectory import write_tum


def interpolate_poses(kf_t: np.ndarray, kf_T: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses (N,4,4) at times t between keyframe poses (K,4,4): linear position, slerp rotation.

    Times outside [kf_t[0], kf_t[-1]] take the nearest keyframe's pose (the pipeline makes the first and
    last readable frames keyframes, so this only happens for unreadable frames at either end).
    """
    kf_t = np.asarray(kf_t, float)
    tc = np.clip(t, kf_t[0], kf_t[-1])
    out = np.tile(np.eye(4), (len(t), 1, 1))
    if len(kf_t) == 1:
        out[:] = kf_T[0]
        return out
    rots = Rotation.from_matrix(kf_T[:, :3, :3])
    out[:, :3, :3] = Slerp(kf_t, rots)(tc).as_matrix()
    for a in range(3):
        out[:, a, 3] = np.interp(tc, kf_t, kf_T[:, a, 3])
    return out


def write_poses_tum(path: Path, t: np.ndarray, T: np.ndarray, t_ns: np.ndarray | None = None) -> None:
    """Camera poses ``T (N, 4, 4)`` at ``t`` seconds as TUM; ``t_ns``, when given, are the exact times."""
    quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # x y z w
    write_tum(path, t, T[:, :3, 3], quat, t_ns=t_ns)


def write_jsonl(path: Path, rows: list[dict]) -> None:
    with atomic_open(path, "w") as f:
        for row in rows:
            f.write(json.dumps(row, separators=(",", ":")) + "\n")


#: keyframe_states.csv's columns, named as in a EuRoC ground truth (state_groundtruth_estimate0/data.csv)
STATE_COLUMNS = ("v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]", "b_w_RS_S_x [rad s^-1]",
                 "b_w_RS_S_y [rad s^-1]", "b_w_RS_S_z [rad s^-1]", "b_a_RS_S_x [m s^-2]", "b_a_RS_S_y [m s^-2]",
                 "b_a_RS_S_z [m s^-2]")


def write_keyframe_states(path: Path, t_ns: np.ndarray, states: np.ndarray) -> None:
    """Each keyframe's velocity (world) and IMU biases (body), one CSV row per keyframe at its exact time."""
    with atomic_open(path, "w") as f:
        f.write("#timestamp [ns]," + ",".join(STATE_COLUMNS) + "\n")
        for t, row in zip(np.asarray(t_ns, dtype=np.int64), np.asarray(states, float)):
            f.write(f"{int(t)}," + ",".join(f"{v:.9g}" for v in row) + "\n")
