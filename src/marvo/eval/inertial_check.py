"""The odometry's inertial and pressure side against ground truth (``python -m marvo.commands.inertial_check``).

For a sequence whose ground truth holds velocities and biases (a generated dive) and a ``marvo run`` folder:

- ``imu``: the run's keyframe intervals preintegrated as the odometry does (``imu.preintegrate``) and scored at
  the true states, chi2 of each ``CombinedImuFactor`` (15 degrees of freedom: a median near 15 says the log and
  its noise model agree);
- ``depth``: the depth factor's residual at the true poses, beside the sigma the odometry gives it;
- ``windows``: per time window, the keyframes' path (``keyframes.tum``) and speed (``keyframe_states.csv``)
  over the truth's: a metric scale error shows here from the start, a scale drift as a trend;
- ``tilt``: at some keyframes, the gravity direction in the body against the truth's (mrad along the body's x
  and y), beside the true and the estimated accelerometer bias over g. At rest a horizontal bias b and a tilt
  b/g read the same, and a down camera over a sloping seabed turns a tilt into scale through the pressure
  (docs/odometry.md, "Metric scale on a transect").
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from marvo.errors import MarvoError

#: degrees of freedom of a ``CombinedImuFactor``'s residual
IMU_FACTOR_DOF = 15


def read_keyframe_states(path) -> tuple[np.ndarray, np.ndarray]:
    """``keyframe_states.csv`` as (times in seconds, (K, 9) velocity, gyro bias, accelerometer bias)."""
    path = Path(path)
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as err:
        raise MarvoError(f"{path}: cannot read the keyframe states ({err}); it is written by `marvo run` with an IMU")
    if data.shape[1] != 10:
        raise MarvoError(f"{path}: {data.shape[1]} columns, expected 10 (time, velocity, gyro and accelerometer biases)")
    return data[:, 0] * 1e-9, data[:, 1:]


def _windows(t: np.ndarray, step: float) -> list[tuple[float, float]]:
    t0, t1 = float(t[0]), float(t[-1])
    edges = np.arange(t0, t1 + step, step)
    return [(a, min(b, t1 + 1e-9)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def inertial_check(sequence_path, run_dir, window_s: float = 10.0, tilt_rows: int = 8) -> dict:
    """What the odometry's IMU, pressure and metric scale got right and wrong on ``run_dir``'s keyframes."""
    import gtsam

    from marvo.eval.trajectory import load_trajectory
    from marvo.io.sequence import Sequence
    from marvo.io.rotations import poses_to_matrices
    from marvo.io.units import STANDARD_GRAVITY_M_S2
    from marvo.odometry.factors import depth_residual
    from marvo.odometry.imu import preintegrate, preintegration_params
    from marvo.odometry.sensors import depth_sensor, imu_noise

    run = Path(run_dir)
    if not (run / "keyframes.tum").is_file():
        raise MarvoError(f"{run / 'keyframes.tum'}: not found; pass the output folder of a `marvo run`")
    seq = Sequence.open(sequence_path)
    t_kf, T_kf = load_trajectory(run / "keyframes.tum")
    gt = seq.groundtruth_at(t_kf)
    T_true = poses_to_matrices(gt[:, 1:4], gt[:, 4:8])  # body in world
    v_true, bg_true, ba_true = gt[:, 8:11], gt[:, 11:14], gt[:, 14:17]
    T_bs = seq.cam0.T_BS
    out: dict = {"keyframes": len(t_kf)}

    noise = imu_noise(seq)
    if noise is not None and seq.imu is not None and np.all(np.isfinite(gt[:, 8:17])):
        params = preintegration_params(noise)
        chi2 = []
        for n in range(len(t_kf) - 1):
            bias_a = gtsam.imuBias.ConstantBias(ba_true[n], bg_true[n])
            pim = gtsam.PreintegratedCombinedMeasurements(params, bias_a)
            preintegrate(pim, seq.imu, t_kf[n], t_kf[n + 1])
            values = gtsam.Values()
            for key, value in enumerate([gtsam.Pose3(T_true[n]), v_true[n], gtsam.Pose3(T_true[n + 1]), v_true[n + 1],
                                         bias_a, gtsam.imuBias.ConstantBias(ba_true[n + 1], bg_true[n + 1])], start=1):
                values.insert(key, value)
            chi2.append(2.0 * gtsam.CombinedImuFactor(1, 2, 3, 4, 5, 6, pim).error(values))
        chi2 = np.asarray(chi2)
        out["imu"] = {"factors": len(chi2), "dof": IMU_FACTOR_DOF, "chi2_median": float(np.median(chi2)),
                      "chi2_mean": float(chi2.mean()), "chi2_max": float(chi2.max())}

    depth = depth_sensor(seq)
    if depth is not None:
        res = [float(depth_residual(gtsam.Pose3(T), z, depth.lever_arm)[0])
               for T, z in zip(T_true, (depth.z_at(t) for t in t_kf)) if z is not None]
        out["depth"] = {"readings": len(res), "residual_mean_m": float(np.mean(res)), "residual_std_m": float(np.std(res)),
                        "sigma_m": float(depth.sigma)}

    states_path = run / "keyframe_states.csv"
    states = read_keyframe_states(states_path) if states_path.is_file() else None
    if states is not None and len(states[0]) != len(t_kf):
        raise MarvoError(f"{states_path}: {len(states[0])} rows for {len(t_kf)} keyframes; both must come from one run")
    cam_true = T_true @ T_bs
    step_est = np.linalg.norm(np.diff(T_kf[:, :3, 3], axis=0), axis=1)
    step_true = np.linalg.norm(np.diff(cam_true[:, :3, 3], axis=0), axis=1)
    rows = []
    for a, b in _windows(t_kf, window_s):
        sel = (t_kf[1:] > a) & (t_kf[1:] <= b)
        row = {"from_s": a - t_kf[0], "to_s": b - t_kf[0], "path_true_m": float(step_true[sel].sum())}
        row["path_ratio"] = float(step_est[sel].sum() / row["path_true_m"]) if row["path_true_m"] > 1e-3 else None
        if states is not None:
            at = (t_kf > a) & (t_kf <= b)
            speed_true = np.linalg.norm(v_true[at], axis=1)
            moving = speed_true > 0.05
            row["speed_ratio"] = (float(np.median(np.linalg.norm(states[1][at][moving, :3], axis=1) / speed_true[moving]))
                                  if moving.any() else None)
        rows.append(row)
    out["windows"] = rows

    R_est = T_kf[:, :3, :3] @ T_bs[:3, :3].T  # body in world
    up_err = np.einsum("nji,j->ni", R_est, [0, 0, 1.0]) - np.einsum("nji,j->ni", T_true[:, :3, :3], [0, 0, 1.0])
    g = noise.gravity_m_s2 if noise is not None else STANDARD_GRAVITY_M_S2
    picks = np.unique(np.linspace(0, len(t_kf) - 1, max(tilt_rows, 1)).round().astype(int))
    out["tilt"] = [{"t_s": float(t_kf[n] - t_kf[0]), "up_error_mrad": (1e3 * up_err[n, :2]).tolist(),
                    "true_accel_bias_over_g_mrad": (1e3 * ba_true[n, :2] / g).tolist(),
                    **({"accel_bias_over_g_mrad": (1e3 * states[1][n, 6:8] / g).tolist()} if states is not None else {})}
                   for n in picks]
    seq.close()
    return out
