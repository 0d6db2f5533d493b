"""The real EuRoC V1_01 snippet (tests/data/euroc_micro) initialises gravity and gyro biases."""
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from marvo.io.sequence import Sequence
from marvo.odometry.imu import static_initialisation
from marvo.odometry.sensors import camera_calibration, imu_noise

EUROC = Path(__file__).resolve().parents[1] / "data" / "euroc_micro"
#: EuRoC's own ground-truth gyro bias at the start of V1_01_easy (state_groundtruth_estimate0, b_w)
V101_GYRO_BIAS = np.array([-0.002229, 0.020700, 0.076350])


def test_euroc_snippet_initialises_gravity_and_gyro_bias():
    with Sequence.open(EUROC) as seq:
        K, T_bs, w, h = camera_calibration(seq)
        noise = imu_noise(seq)
        init = static_initialisation(seq.imu, seq.timestamps_ns[0] * 1e-9, R_bi=noise.T_BS[:3, :3])
        q_wxyz = seq.groundtruth[0, 4:8]
    assert (w, h) == (752, 480) and K[0, 0] > 400
    assert noise.rate_hz == 200.0
    assert init.low_motion  # the MAV sits on the ground, rotors vibrating
    np.testing.assert_allclose(init.gyro_bias, V101_GYRO_BIAS, atol=2e-3)
    R_gt = Rotation.from_quat(q_wxyz[[1, 2, 3, 0]]).as_matrix()
    # the world's up axis seen in the body, estimated vs Vicon
    angle = np.degrees(np.arccos(np.clip(R_gt[2] @ init.R_wb[2], -1.0, 1.0)))
    assert angle < 1.0
    assert abs(init.gravity - 9.81) < 0.1
