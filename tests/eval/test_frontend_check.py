"""The ground-truth front-end check on the exact flat-floor dive: true matches reproject onto themselves,
wrong ones do not, and the tracker's pose errors are measured against the true relative pose."""
import numpy as np
import pytest

from marvo.eval.frontend_check import frontend_check, groundtruth_camera_poses, reprojection_error_px, summarise
from marvo.io.sequence import Sequence
from marvo.odometry.sensors import camera_calibration

from odometry.planar_dive import write_dive


@pytest.fixture(scope="module")
def dive(tmp_path_factory):
    return write_dive(tmp_path_factory.mktemp("fc") / "seq", seconds=4.0, with_depth=True)


def test_true_correspondences_reproject_onto_themselves(dive):
    seq = Sequence.open(dive)
    K = camera_calibration(seq)[0]
    Ta, Tb = groundtruth_camera_poses(seq, [5, 12])
    depth = seq.depth(5)
    k0 = np.array([[40.0, 30.0], [80.0, 60.0], [120.0, 90.0]])
    # project the same floor points into frame 12 by hand
    z = depth[k0[:, 1].astype(int), k0[:, 0].astype(int)]
    X_w = (np.c_[k0, np.ones(3)] @ np.linalg.inv(K).T * z[:, None]) @ Ta[:3, :3].T + Ta[:3, 3]
    X_b = (X_w - Tb[:3, 3]) @ Tb[:3, :3]
    k1 = (X_b / X_b[:, 2:]) @ K.T
    T_ba = np.linalg.inv(Tb) @ Ta
    assert reprojection_error_px(k0, k1[:, :2], depth, T_ba, K).max() < 1e-6
    assert reprojection_error_px(k0, k1[:, :2] + [2.0, 0.0], depth, T_ba, K) == pytest.approx(np.full(3, 2.0))
    seq.close()


def test_orb_on_the_exact_dive_is_precise_and_its_direction_right(dive):
    rows = frontend_check(dive, ["orb"], gap=8, every=5)["orb"]
    s = summarise(rows)
    assert s["pairs"] == len(rows) == 7
    assert s["precision@3px"] > 0.9 and s["median_err_px"] < 1.0
    assert s["rot_err_deg"] < 0.1  # the true rotation is the prior
    # the vehicle starts at rest; the pairs that moved get a direction within a few degrees of the truth
    moving = [r for r in rows if r["model"] == "prior-rotation"]
    assert len(moving) >= 3 and max(r["dir_err_deg"] for r in moving) < 5.0


def test_a_sequence_without_ground_truth_is_a_one_line_error(dive, tmp_path):
    import shutil

    from marvo.errors import MarvoError

    copy = tmp_path / "nogt"
    shutil.copytree(dive, copy)
    shutil.rmtree(copy / "mav0" / "state_groundtruth_estimate0")
    with pytest.raises(MarvoError, match="no ground truth"):
        frontend_check(copy, ["orb"])


def test_covisibility_of_a_flat_floor_is_the_footprints_overlap(dive):
    """A downward camera over a flat floor moved sideways by a share of its footprint sees one minus that
    share again (footprint width = image width x depth / fx); a run on a dive without depth is refused."""
    from marvo.eval.loop_check import covisibility, loop_precision_recall
    from marvo.errors import MarvoError

    seq = Sequence.open(dive)
    K = camera_calibration(seq)[0]
    depth = seq.depth(0)
    T = groundtruth_camera_poses(seq, [0])[0]
    z = float(np.median(depth[depth > 0]))
    width_m = depth.shape[1] * z / K[0, 0]
    for share in (0.0, 0.25, 0.5, 1.2):
        Tj = T.copy()
        Tj[:3, 3] += T[:3, 0] * share * width_m  # along the camera's x axis
        assert covisibility(depth, T, Tj, K, step=4) == pytest.approx(max(0.0, 1.0 - share), abs=0.03)
    seq.close()
    bare = write_dive(dive.parent / "bare", seconds=1.0)
    (dive.parent / "run").mkdir()
    (dive.parent / "run" / "log.jsonl").write_text('{"keyframe": 0, "frame": 0, "t": 1700000000.0}\n')
    with pytest.raises(MarvoError, match="no depth0/"):
        loop_precision_recall(bare, dive.parent / "run")


def test_loop_precision_judges_each_loop_edge_by_its_agreement_with_the_truth(dive, tmp_path):
    """Three loop edges among four keyframes of the dive: one exact, one whose direction is 7 deg off (a ripple's
    alias) and one whose rotation is 2 deg off. Precision counts only the exact one; the median rotation error
    is that of the three edges."""
    import json

    from marvo.eval.loop_check import loop_precision_recall
    from marvo.io.posegraph import PoseGraph3D, write_g2o
    from marvo.odometry.pose_graph import _to7

    seq = Sequence.open(dive)
    frames = [0, 10, 20, 30]
    times = [float(seq.timestamps_ns[f]) * 1e-9 for f in frames]
    T = groundtruth_camera_poses(seq, frames)
    seq.close()
    run = tmp_path / "run"
    run.mkdir()
    (run / "log.jsonl").write_text("".join(json.dumps({"keyframe": k, "frame": f, "t": t}) + "\n"
                                           for k, (f, t) in enumerate(zip(frames, times))))
    exact = np.linalg.inv(T[0]) @ T[2]
    aside = np.linalg.inv(T[1]) @ T[3]
    c, s = np.cos(np.radians(7.0)), np.sin(np.radians(7.0))
    aside[:3, 3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ aside[:3, 3]  # turned about the optical axis
    turned = np.linalg.inv(T[0]) @ T[3]
    turned[:3, :3] = turned[:3, :3] @ np.array([[1, 0, 0], [0, np.cos(0.035), -np.sin(0.035)], [0, np.sin(0.035), np.cos(0.035)]])
    graph = PoseGraph3D(ids=np.arange(4), poses=np.array([_to7(x) for x in T]), edges=np.array([[0, 2], [1, 3], [0, 3]]),
                        measurements=np.array([_to7(exact), _to7(aside), _to7(turned)]), information=np.tile(np.eye(6), (3, 1, 1)))
    write_g2o(run / "pose_graph.g2o", graph)
    got = loop_precision_recall(dive, run, min_time_gap_s=0.5)
    assert got["loops"] == 3 and got["correct_loops"] == 1, got
    assert got["precision"] == pytest.approx(1 / 3)
    assert got["median_rotation_error_deg"] == pytest.approx(0.0, abs=1e-6)
