"""Loop closures (candidates, verification, information) and the keyframe pose graph (export, SE(2)
projection, optimisation with a loop)."""
import gtsam
import numpy as np
import pytest

from marvo.matching import get_matcher
from marvo.errors import MarvoError
from marvo.odometry.loop_closure import LoopClosure, LoopConfig, candidate_pairs, loop_information, verify_loop
from marvo.odometry.pose_graph import PoseGraphConfig, _from7, build_pose_graph, optimise_pose_graph, project_se2

from odometry import synthetic as syn
from odometry.planar_dive import render, seafloor_texture

W, H = 160, 120
K = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1.0]])


def _camera(x, y, yaw, z=-5.0):
    return gtsam.Pose3(gtsam.Rot3.Yaw(yaw), np.array([x, y, z])).compose(gtsam.Pose3(syn.T_BS_DOWN))


@pytest.fixture(scope="module")
def texture():
    return seafloor_texture(3)


def test_verify_loop_accepts_a_revisit_and_rejects_another_place(texture):
    Ti, Tj = _camera(1.0, 1.0, 0.0), _camera(1.6, 1.2, 0.4)  # same area, turned, 0.6 m aside
    img_i, img_j = render(texture, Ti, K, (W, H)), render(texture, Tj, K, (W, H))
    drift = gtsam.Pose3(gtsam.Rot3.Yaw(0.03), np.array([0.1, -0.05, 0.0]))
    Tj_est = drift.compose(Tj)  # the estimate has drifted a little
    got = verify_loop(img_i, img_j, Ti.matrix(), Tj_est.matrix(), get_matcher("orb"), K, LoopConfig())
    assert got is not None
    T_ij, info, n = got
    true = Ti.between(Tj)
    assert n >= 40
    angle = np.degrees(np.arccos(np.clip((np.trace(true.rotation().matrix().T @ T_ij[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 3.0  # ORB on 160x120 frames, homography decomposition
    t_true = np.asarray(true.translation())
    cos = T_ij[:3, 3] @ t_true / np.linalg.norm(T_ij[:3, 3]) / np.linalg.norm(t_true)
    assert cos > np.cos(np.radians(15))
    assert np.all(np.linalg.eigvalsh(info) > 0)
    far = render(texture, _camera(5.0, -4.0, 1.0), K, (W, H))
    assert verify_loop(img_i, far, Ti.matrix(), Tj_est.matrix(), get_matcher("orb"), K, LoopConfig()) is None


def test_a_loop_measures_the_yaw_the_gyro_let_drift(texture):
    """The estimate of camera j has drifted 3 deg in yaw: the loop edge's rotation is measured by the images in
    yaw (roll and pitch from the estimate) and lands within 0.3 deg of the truth, where keeping the estimate's
    rotation (the former rule) loses the loop or keeps the 3 deg; its information is firmest about the
    world's vertical."""
    from marvo.geometry import rotation_angle_deg

    Ti, Tj = _camera(1.0, 1.0, 0.0), _camera(1.3, 1.1, 0.4)
    img_i, img_j = render(texture, Ti, K, (W, H)), render(texture, Tj, K, (W, H))
    Tj_est = gtsam.Pose3(gtsam.Rot3.Yaw(np.radians(3.0)), np.zeros(3)).compose(Tj).matrix()
    Tj_est[:3, 3] = Tj.translation()  # a yaw drift, not a position one
    true = Ti.between(Tj).matrix()
    got = verify_loop(img_i, img_j, Ti.matrix(), Tj_est, get_matcher("orb"), K, LoopConfig())
    assert got is not None
    assert rotation_angle_deg(true[:3, :3].T @ got[0][:3, :3]) < 0.3
    info = got[1][3:, 3:]
    up_j = Tj_est[2, :3]
    across = np.cross(up_j, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    assert up_j @ info @ up_j > 10 * (across @ info @ across)
    # the former rule, the estimate's rotation held, cannot take the drift out: the loop is lost or keeps it
    held = verify_loop(img_i, img_j, Ti.matrix(), Tj_est, get_matcher("orb"), K, LoopConfig(rotation="estimate"))
    assert held is None or rotation_angle_deg(true[:3, :3].T @ held[0][:3, :3]) > 2.5


def test_a_yaw_measured_loop_is_checked_against_the_estimate_only_as_far_as_the_drift_allows(texture):
    """The estimate puts camera j at the revisit's true distance but 60 deg round: after 20 m flown, 3 % drift
    (0.6 m) exceeds the 0.32 m offset, so the estimate's direction says nothing and the loop stands, with the
    images' direction; flown 1 m, the 15 deg check holds and the loop is refused."""
    Ti, Tj = _camera(1.0, 1.0, 0.0), _camera(1.3, 1.1, 0.1)
    img_i, img_j = render(texture, Ti, K, (W, H)), render(texture, Tj, K, (W, H))
    Tj_est = Tj.matrix()
    d = Tj_est[:3, 3] - Ti.translation()
    c, s_ = np.cos(np.radians(60)), np.sin(np.radians(60))
    Tj_est[:3, 3] = Ti.translation() + np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1], d[2]])
    far = verify_loop(img_i, img_j, Ti.matrix(), Tj_est, get_matcher("orb"), K, LoopConfig(), path_m=20.0)
    assert far is not None
    t_true = np.asarray(Ti.between(Tj).translation())
    t = far[0][:3, 3]
    assert np.degrees(np.arccos(t @ t_true / np.linalg.norm(t) / np.linalg.norm(t_true))) < 10.0
    assert verify_loop(img_i, img_j, Ti.matrix(), Tj_est, get_matcher("orb"), K, LoopConfig(), path_m=1.0) is None


class _GivenMatches:
    """A matcher that returns fixed matches, whatever the images."""

    rotation_invariant = True

    def __init__(self, k0, k1):
        self.result = {"keypoints0": k0, "keypoints1": k1, "confidence": np.ones(len(k0))}

    def match(self, img0, img1):
        return self.result


def _project(T_ij: np.ndarray, X_i: np.ndarray) -> np.ndarray:
    """Pixels in camera j of points given in camera i."""
    X_j = (np.linalg.inv(T_ij) @ np.c_[X_i, np.ones(len(X_i))].T).T[:, :3]
    x = X_j @ K.T
    return x[:, :2] / x[:, 2:]


def test_a_loop_whose_matches_hold_two_directions_is_refused():
    """A cross-leg revisit 2.4 m apart over a rippled seabed: besides the true matches, a second set is
    shifted by one ripple wavelength (the other camera 0.3 m aside, 7 deg off in direction). With the rival
    set at 80 % of the true one's size the images cannot tell the two directions apart and the loop is
    refused; at 30 % (chance consensus) it stands, with the true direction."""
    rng = np.random.default_rng(3)
    Ti, Tj = _camera(0.0, 0.0, 0.0).matrix(), _camera(2.4, 0.0, np.pi).matrix()
    T_ij = np.linalg.inv(Ti) @ Tj
    T_alias = np.linalg.inv(Ti) @ _camera(2.4, 0.3, np.pi).matrix()

    def points(n):
        return np.c_[rng.uniform(-1.2, 1.2, (n, 2)), np.full(n, 2.9) + rng.normal(0, 0.02, n)]

    X_true, X_alias = points(150), points(120)
    noise = lambda n: rng.normal(0, 0.3, (n, 2))  # noqa: E731
    k0 = np.r_[_project(np.eye(4), X_true), _project(np.eye(4), X_alias), rng.uniform(0, 160, (60, 2))]
    k1 = np.r_[_project(T_ij, X_true) + noise(150), _project(T_alias, X_alias) + noise(120), rng.uniform(0, 160, (60, 2))]
    img = np.zeros((H, W), np.uint8)
    t_true = T_ij[:3, 3]
    cfg = LoopConfig()
    assert verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, cfg, path_m=30.0) is None
    few = np.r_[np.arange(150), 150 + np.arange(36), 270 + np.arange(60)]  # the rival set at 30 %
    got = verify_loop(img, img, Ti, Tj, _GivenMatches(k0[few], k1[few]), K, cfg, path_m=30.0)
    assert got is not None
    t = got[0][:3, 3]
    assert np.degrees(np.arccos(t @ t_true / np.linalg.norm(t) / np.linalg.norm(t_true))) < 1.0


def test_a_loop_whose_inliers_lie_off_the_scene_distance_is_refused():
    """A cross-leg revisit 2.2 m apart over a seabed 2.9 m below: matches that slid along the baseline fit the
    epipolar geometry of a direction 10 deg off (camera j 0.38 m higher) as points 12 m away. With keyframe i's
    scene distance given, those inliers triangulate at ~4x it and the loop is refused (unless the drift allowed
    exceeds the offset); without it the loop stands, 10 deg off; the true matches stand, in the true direction."""
    rng = np.random.default_rng(5)
    Ti, Tj = _camera(0.0, 0.0, 0.0).matrix(), _camera(2.4, 0.0, np.pi).matrix()
    T_ij = np.linalg.inv(Ti) @ Tj
    T_slid = np.linalg.inv(Ti) @ _camera(2.4, 0.0, np.pi, z=-5.0 + 0.38).matrix()

    def matches(T, depth, n=200, x=(-0.3, 0.3)):
        X = np.c_[rng.uniform(*x, n) * depth, rng.uniform(-0.3, 0.3, n) * depth, depth + rng.normal(0, 0.02 * depth, n)]
        return _project(np.eye(4), X), _project(T, X) + rng.normal(0, 0.3, (n, 2))

    img = np.zeros((H, W), np.uint8)
    cfg = LoopConfig()
    k0, k1 = matches(T_slid, 12.0)
    off_deg = lambda t: np.degrees(np.arccos(t @ T_ij[:3, 3] / np.linalg.norm(t) / np.linalg.norm(T_ij[:3, 3])))  # noqa: E731
    assert off_deg(verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, cfg, path_m=30.0)[0][:3, 3]) > 7.0
    assert verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, cfg, path_m=30.0, distance_i=2.9) is None
    # where the drift allowed (3 % of 100 m) exceeds the estimate's offset, its length says nothing of the depths
    assert verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, cfg, path_m=100.0, distance_i=2.9) is not None
    # the true matches lie where both cameras see the seabed (the views overlap by 40 % of their width)
    k0, k1 = matches(T_ij, 2.9, x=(0.2, 0.6))
    got = verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, cfg, path_m=30.0, distance_i=2.9)
    assert got is not None and off_deg(got[0][:3, 3]) < 1.0


def test_overlap_boxes_hold_the_part_of_the_view_the_other_keyframe_sees():
    """Two down-looking cameras 2.4 m apart over a seabed 2.9 m below see a strip W - f 2.4 / 2.9 = 60.7 px wide
    in common (the full height): on the side of image i towards camera j, and on the other side of image j."""
    from marvo.odometry.loop_closure import overlap_boxes

    Ti, Tj = _camera(0.0, 0.0, 0.0).matrix(), _camera(2.4, 0.0, 0.0).matrix()
    strip = W - K[0, 0] * 2.4 / 2.9
    box_i, box_j, share = overlap_boxes(2.9, Ti, Tj, K, W, H, margin_px=0.0, step=1)
    assert share == pytest.approx(strip / W, abs=0.01)
    side = np.sign((np.linalg.inv(Ti) @ Tj)[0, 3])  # + when camera j lies along image i's +u
    for box, towards in ((box_i, side), (box_j, -side)):
        assert abs((box[2] - box[0]) - strip) <= 1.5 and (box[1], box[3]) == (0, H)
        assert (box[2] == W) if towards > 0 else (box[0] == 0)
    widened = overlap_boxes(2.9, Ti, Tj, K, W, H, margin_px=10.0, step=1)[0]
    assert widened[2] - widened[0] == pytest.approx(box_i[2] - box_i[0] + 10, abs=1)
    # keyframes a view apart share nothing
    assert overlap_boxes(2.9, Ti, _camera(6.0, 0.0, 0.0).matrix(), K, W, H, margin_px=0.0) is None


def test_a_cross_leg_loop_is_matched_inside_the_predicted_overlap_only():
    """A learned matcher shown two views that overlap by a third matches the rest of each image as well. With
    the matches outside the estimate's predicted overlap (here a consistent false set, as if the other camera
    were 0.85 m away, 45 deg off the estimate's direction) the direction RANSAC takes the false set and the loop
    is refused; matched inside the overlap only, the loop is the true one.
    The images the matcher is given are the keyframes' with the outside filled by their mean colour."""
    rng = np.random.default_rng(7)
    Ti, Tj = _camera(0.0, 0.0, 0.0).matrix(), _camera(2.4, 0.0, np.pi).matrix()
    T_ij = np.linalg.inv(Ti) @ Tj
    T_false = np.linalg.inv(Ti) @ _camera(0.6, 0.6, np.pi).matrix()

    def matches(T, x, n):
        X = np.c_[rng.uniform(*x, n) * 2.9, rng.uniform(-0.4, 0.4, n) * 2.9, np.full(n, 2.9) + rng.normal(0, 0.02, n)]
        return _project(np.eye(4), X), _project(T, X) + rng.normal(0, 0.3, (n, 2))

    side = np.sign(T_ij[0, 3])
    true0, true1 = matches(T_ij, (0.25 * side, 0.6 * side) if side > 0 else (0.6 * side, 0.25 * side), 60)
    false0, false1 = matches(T_false, (-0.6, -0.2) if side > 0 else (0.2, 0.6), 200)
    keep = lambda k: (k[:, 0] >= 0) & (k[:, 0] < W) & (k[:, 1] >= 0) & (k[:, 1] < H)  # noqa: E731
    ok = keep(false0) & keep(false1)
    k0, k1 = np.r_[true0, false0[ok]], np.r_[true1, false1[ok]]
    img = rng.integers(0, 255, (H, W), np.uint8)

    class Seen(_GivenMatches):
        def match(self, img0, img1):
            self.images = (img0, img1)
            return super().match(img0, img1)

    off_deg = lambda t: np.degrees(np.arccos(t @ T_ij[:3, 3] / np.linalg.norm(t) / np.linalg.norm(T_ij[:3, 3])))  # noqa: E731
    # the structure check and the yaw search are other tests'; here only the masking acts
    cfg = LoopConfig(max_structure_ratio=1e9, rotation="estimate")
    whole = verify_loop(img, img, Ti, Tj, _GivenMatches(k0, k1), K, LoopConfig(max_structure_ratio=1e9, rotation="estimate",
                        mask_outside_overlap=False), path_m=10.0, distance_i=2.9)
    assert whole is None
    seen = Seen(k0, k1)
    got = verify_loop(img, img, Ti, Tj, seen, K, cfg, path_m=10.0, distance_i=2.9)
    assert got is not None and off_deg(got[0][:3, 3]) < 1.0
    given_i = seen.images[0]
    outside = given_i[:, :40] if side > 0 else given_i[:, -40:]
    assert np.all(outside == outside.flat[0]) and not np.array_equal(given_i, img)


def test_a_loop_across_a_narrow_strip_keeps_the_estimates_rotation():
    """Views 3.0 m apart over a seabed 2.9 m below share a strip 36 px wide (22 % of the view): across it a turn
    about the optical axis looks like a sideways shift, so the loop keeps the estimate's rotation (here 1 deg off
    the truth) instead of measuring its yaw; with ``min_yaw_overlap`` 0 the yaw is measured."""
    rng = np.random.default_rng(9)
    Ti, Tj = _camera(0.0, 0.0, 0.0).matrix(), _camera(3.2, 0.0, np.pi).matrix()
    T_ij = np.linalg.inv(Ti) @ Tj
    Tj_est = _camera(3.2, 0.0, np.pi + np.radians(1.0)).matrix()
    offset, half = abs(T_ij[0, 3]) / 2.9, W / 2 / K[0, 0]  # in units of the seabed's distance
    assert (2 * half - offset) / (2 * half) == pytest.approx(0.22, abs=0.01)
    x = np.sort([np.sign(T_ij[0, 3]) * (offset - half + 0.03), np.sign(T_ij[0, 3]) * (half - 0.03)])
    X = np.c_[rng.uniform(*x, 80) * 2.9, rng.uniform(-0.4, 0.4, 80) * 2.9, np.full(80, 2.9) + rng.normal(0, 0.02, 80)]
    k0, k1 = _project(np.eye(4), X), _project(T_ij, X) + rng.normal(0, 0.3, (80, 2))
    img = np.zeros((H, W), np.uint8)
    R_est = (np.linalg.inv(Ti) @ Tj_est)[:3, :3]
    kept = verify_loop(img, img, Ti, Tj_est, _GivenMatches(k0, k1), K, LoopConfig(max_structure_ratio=1e9), path_m=10.0,
                       distance_i=2.9)
    assert kept is not None and np.allclose(kept[0][:3, :3], R_est)
    measured = verify_loop(img, img, Ti, Tj_est, _GivenMatches(k0, k1), K,
                           LoopConfig(max_structure_ratio=1e9, min_yaw_overlap=0.0), path_m=10.0, distance_i=2.9)
    assert measured is not None and not np.allclose(measured[0][:3, :3], R_est)


def test_odometry_edges_take_the_gyro_rotation_sigma_with_an_imu():
    truth, _ = _square_loop()
    cfg = PoseGraphConfig()
    for imu, sigma_deg in ((True, cfg.odom_sigma_rot_imu_deg), (False, cfg.odom_sigma_rot_deg)):
        info = build_pose_graph(list(range(len(truth))), truth, [], cfg, imu=imu).information[0]
        np.testing.assert_allclose(np.diag(info)[3:], 1 / np.radians(sigma_deg) ** 2)


def test_loop_information_is_weak_along_the_direction():
    u = np.array([1.0, 0.0, 0.0])
    info = loop_information(u, 2.0, LoopConfig())
    cov = np.linalg.inv(info[:3, :3])
    assert cov[0, 0] > 50 * cov[1, 1] and np.isclose(cov[1, 1], cov[2, 2])


def test_candidates_are_near_in_space_far_in_time():
    pos = np.array([[0.0, 0, 0], [5.0, 0, 0], [10.0, 0, 0], [0.5, 0.2, 0], [5.2, 0, 0]])
    times = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    thumbs = [np.ones(4) / 2] * 5
    pairs = candidate_pairs(pos, times, thumbs, LoopConfig(radius_m=1.0, min_time_gap_s=15.0))
    assert {(i, j) for _, i, j in pairs} == {(0, 3), (1, 4)}


def _revisits_of_two_places():
    """Five keyframes: 3 comes back to 0 and 1 (1 looks more alike in the thumbnails, 0 shares 80 % of the view
    by the estimate, 1 40 %), 4 comes back to 2 (30 %). Positions, times, thumbnails and the predicted overlap."""
    pos = np.array([[0.0, 0, 0], [0.4, 0, 0], [5.0, 0, 0], [0.1, 0, 0], [5.3, 0, 0]])
    times = np.array([0.0, 1.0, 2.0, 30.0, 40.0])
    unit = lambda v: np.asarray(v, float) / np.linalg.norm(v)  # noqa: E731
    thumbs = [unit([1, 0, 0]), unit([1, 1, 0]), unit([0, 0, 1]), unit([1, 1, 0.1]), unit([0, 0.2, 1])]
    share = {(0, 3): 0.8, (1, 3): 0.4, (2, 4): 0.3}
    return pos, times, thumbs, lambda i, j: share.get((i, j), 0.0)


def test_candidates_ranked_by_predicted_overlap_take_the_older_keyframe_that_shares_most():
    """Keyframe 3 revisits 0 and 1; 1 looks more alike in the thumbnails, 0 shares more of the view by the
    estimate. "appearance" takes 1, "overlap" takes 0; under the cap the candidates with most overlap stay."""
    pos, times, thumbs, overlap = _revisits_of_two_places()
    cfg = LoopConfig(radius_m=1.0, min_time_gap_s=15.0, min_predicted_overlap=0.1, max_revisit_candidates=0)
    assert {(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, cfg, overlap)} == {(1, 3), (2, 4)}
    ranked = LoopConfig(radius_m=1.0, min_time_gap_s=15.0, min_predicted_overlap=0.1, candidate_rank="overlap",
                        max_revisit_candidates=0)
    pairs = candidate_pairs(pos, times, thumbs, ranked, overlap)
    assert [(i, j) for _, i, j in pairs] == [(0, 3), (2, 4)]  # most overlap first
    assert pairs[0][0] == pytest.approx(float(thumbs[0] @ thumbs[3]))  # the score is still the appearance
    capped = LoopConfig(radius_m=1.0, min_time_gap_s=15.0, min_predicted_overlap=0.1, candidate_rank="overlap",
                        max_candidates=1, max_revisit_candidates=0)
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, capped, overlap)] == [(0, 3)]
    # without a predicted overlap the rank falls back on the appearance
    assert {(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, ranked)} == {(1, 3), (2, 4)}
    with pytest.raises(MarvoError, match="loops.candidate_rank 'size'"):
        candidate_pairs(pos, times, thumbs, LoopConfig(candidate_rank="size"))


def test_revisit_candidates_add_the_partner_with_most_overlap_beside_the_appearance_one():
    """max_revisit_candidates: keyframe 3's appearance partner is 1 (40 % overlap); 0 shares 80 % of its view,
    a revisit, so (0, 3) is verified too; keyframe 4's best overlap (30 %) is no revisit and adds nothing."""
    pos, times, thumbs, overlap = _revisits_of_two_places()
    base = dict(radius_m=1.0, min_time_gap_s=15.0, min_predicted_overlap=0.1)
    none = LoopConfig(**base, max_revisit_candidates=0)
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, none, overlap)] == [(1, 3), (2, 4)]
    cfg = LoopConfig(**base, max_revisit_candidates=5)
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, cfg, overlap)] == [(1, 3), (2, 4), (0, 3)]
    # a revisit that already is the candidate is not verified twice; without predicted overlaps nothing is added
    ranked = LoopConfig(**base, max_revisit_candidates=5, candidate_rank="overlap")
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, ranked, overlap)] == [(0, 3), (2, 4)]
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, cfg)] == [(1, 3), (2, 4)]
    strict = LoopConfig(**base, max_revisit_candidates=5, revisit_overlap=0.9)  # 80 % is no revisit then
    assert [(i, j) for _, i, j in candidate_pairs(pos, times, thumbs, strict, overlap)] == [(1, 3), (2, 4)]


def test_a_loop_candidate_whose_frame_cannot_be_read_is_skipped_and_logged(caplog):
    """The loop search re-reads keyframe images; one that fails to read (a deleted or truncated PNG) drops that
    candidate with a warning naming both frames, and the other candidates are still verified."""
    from types import SimpleNamespace

    from marvo.odometry.loop_closure import detect_loops

    class Frames:
        def __init__(self):
            self.read = []

        def image(self, frame):
            self.read.append(frame)
            if frame == 30:
                raise OSError("cam0/data/30.png: truncated")
            return np.zeros((H, W), np.uint8)

    kf = SimpleNamespace(ids=[0, 1, 2, 3], times=[0.0, 5.0, 20.0, 25.0], frames=[0, 5, 20, 30], constraints=[])
    T = np.stack([np.eye(4)] * 4)
    T[1, 0, 3] = T[3, 0, 3] = 1.0  # 0 and 2 share a place, so do 1 and 3
    frames = Frames()
    with caplog.at_level("WARNING", logger="marvo.odometry"):
        loops = detect_loops(frames, kf, T, [np.ones(4) / 2] * 4, get_matcher("orb"), K, LoopConfig(radius_m=0.5))
    assert loops == []  # blank images verify nothing
    assert 20 in frames.read  # the readable candidate (0, 2) was still tried
    assert "frames 5 and 30 skipped: a frame could not be read" in caplog.text


def test_a_candidate_whose_views_cannot_overlap_is_left_out():
    """Down-looking keyframes over a seabed 1.5 m below: 2.8 m apart their views share nothing (the lit 9C
    survey's false loops), 0.6 m apart they share most; the overlap follows the footprint, and the scene
    distance comes from the constraints' unit-baseline depths times the estimated baselines."""
    from types import SimpleNamespace

    from marvo.odometry.loop_closure import predicted_overlap, scene_distances

    K = np.array([[250.0, 0, 160], [0, 250.0, 120], [0, 0, 1]])  # 320x240, 1.28 m wide footprint at 1 m
    down = np.diag([1.0, -1.0, -1.0])  # camera z down

    def cam(x, y):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = down, [x, y, 1.5]
        return T

    T = np.array([cam(0, 0), cam(0.5, 0), cam(2.8, 0), cam(0.6, 0.1), cam(1.0, 0)])
    # footprint 1.92 m wide at 1.5 m: 0.6 m across keeps 1 - 0.6 / 1.92 of it, along y 0.1 of 1.44 m
    assert predicted_overlap(1.5, T[0], T[3], K, 320, 240) == pytest.approx((1 - 0.6 / 1.92) * (1 - 0.1 / 1.44), abs=0.05)
    assert predicted_overlap(1.5, T[0], T[2], K, 320, 240) == 0.0
    assert predicted_overlap(5.0, T[0], T[2], K, 320, 240) > 0.5  # the same offset over a deeper scene overlaps
    # constraints into keyframes 1, 2, 4 (ids 10, 11, 12, 13, 14), each with a unit-baseline median depth
    cons = [SimpleNamespace(kf_i=10, kf_j=11, median_depth=3.0), SimpleNamespace(kf_i=11, kf_j=12, median_depth=1.5 / 2.3),
            SimpleNamespace(kf_i=13, kf_j=14, median_depth=1.5 / np.hypot(0.4, 0.1)), SimpleNamespace(kf_i=12, kf_j=13, median_depth=None)]
    d = scene_distances(SimpleNamespace(ids=[10, 11, 12, 13, 14], constraints=cons), T)
    np.testing.assert_allclose(d, [1.5, 1.5, 1.5, 1.5, 1.5], rtol=1e-9)
    assert scene_distances(SimpleNamespace(ids=[10, 11], constraints=[]), T[:2]) is None
    # the loop search leaves the 2.8 m pair out and keeps the 0.6 m one
    times = np.array([0.0, 1.0, 20.0, 30.0, 40.0])
    thumbs = [np.ones(4) / 2] * 5
    cfg = LoopConfig(radius_m=3.0, min_time_gap_s=15.0, max_revisit_candidates=0)
    gate = lambda i, j: predicted_overlap(d[i], T[i], T[j], K, 320, 240)  # noqa: E731
    # each later keyframe keeps its best candidate: 2.3 m apart (1, 2) shares none of the view, 1.8 m (2, 4) 6 %,
    # so 4 falls back on keyframe 0, 1.0 m away (48 %)
    assert {(i, j) for _, i, j in candidate_pairs(T[:, :3, 3], times, thumbs, cfg)} == {(0, 3), (1, 2), (2, 4)}
    assert {(i, j) for _, i, j in candidate_pairs(T[:, :3, 3], times, thumbs, cfg, gate)} == {(0, 3), (0, 4)}


def _square_loop(n_side=5, step=1.0):
    """Keyframe camera poses around a square, with the estimate drifting in yaw."""
    truth, est = [], []
    yaw_drift = 0.0
    p, yaw = np.zeros(3), 0.0
    for side in range(4):
        for _ in range(n_side):
            truth.append(gtsam.Pose3(gtsam.Rot3.Yaw(yaw), p.copy()).matrix())
            p = p + step * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        yaw += np.pi / 2
    truth = np.array(truth)
    est = [truth[0]]
    for a in range(1, len(truth)):
        rel = np.linalg.inv(truth[a - 1]) @ truth[a]
        yaw_drift = 0.01  # a hundredth of a radian per step
        est.append(est[-1] @ gtsam.Pose3(gtsam.Rot3.Yaw(yaw_drift), np.zeros(3)).matrix() @ rel)
    return truth, np.array(est)


def test_pose_graph_loop_edge_pulls_the_drifted_square_closed():
    truth, est = _square_loop()
    n = len(truth)
    loop_T = np.linalg.inv(truth[n - 1]) @ truth[0]  # last keyframe sees the first again
    loop = LoopClosure(i=0, j=n - 1, T_ij=np.linalg.inv(loop_T), information=np.diag([1e4] * 3 + [1e5] * 3),
                       inliers=100, appearance=1.0)
    graph = build_pose_graph(list(range(n)), est, [loop])
    assert graph.num_edges == n  # n-1 odometry + 1 loop
    g2, aside = project_se2(graph)
    np.testing.assert_allclose(g2.poses[:, :2], est[:, :2, 3], atol=1e-9)
    np.testing.assert_allclose(aside[:, 0], est[:, 2, 3], atol=1e-9)
    end_before = np.linalg.norm(est[-1][:3, 3] - truth[-1][:3, 3])
    # the pgo room's LM and its default (RL-PGO's own behaviour is exercised by the pgo tests); the square's
    # yaw drift is 8 times what its odometry edges' sigma allows, so the consistency check is off here
    for kwargs in ({"method": "lm"}, {"method": "default"}):
        opt, info = optimise_pose_graph(graph, None, np.eye(4), None, inlier_probability=None, **kwargs)
        end_after = np.linalg.norm(opt[-1][:3, 3] - truth[-1][:3, 3])
        assert end_after < 0.3 * end_before, info
        # the report: the drift's orientation cost and F before, both far lower after
        assert info["oc_log_after"] < 0.3 * info["oc_log_before"] and info["F_after"] < 0.02 * info["F_before"], info
    # the default's agent acted on the drifted graph: its rollout lowered OC_log
    assert info["rl"]["oc_log_best"] < 0.9 * info["rl"]["oc_log_start"], info["rl"]
    # and the report says which of the default's stages did the work, among those it ran
    assert info["winner"] in info["stages"] and "F" in info["stages"][info["winner"]], info["stages"]
    # measurements round-trip through the (x y z qx qy qz qw) rows
    np.testing.assert_allclose(_from7(graph.measurements[0]), np.linalg.inv(est[0]) @ est[1], atol=1e-9)


def test_depth_factors_keep_the_pressure_depth_when_a_loop_pulls_z():
    """A loop edge (sigma 10 cm, like a verified loop's across-direction sigma) that claims the last
    keyframe is 0.5 m off in z: without the pressure depths the optimiser bends the depth profile; with
    them (sigma 1 cm) every keyframe stays near its reading."""
    from types import SimpleNamespace

    truth, _ = _square_loop()
    n = len(truth)
    loop_T = np.linalg.inv(truth[n - 1]) @ truth[0]
    loop_T[2, 3] += 0.5
    loop = LoopClosure(i=0, j=n - 1, T_ij=np.linalg.inv(loop_T), information=np.diag([1e2] * 3 + [1e5] * 3),
                       inliers=100, appearance=1.0)
    graph = build_pose_graph(list(range(n)), truth, [loop])
    depth = SimpleNamespace(lever_arm=np.zeros(3), sigma=0.01)
    kf_z = list(truth[:, 2, 3])
    free, _ = optimise_pose_graph(graph, None, np.eye(4), None, method="lm", inlier_probability=None)
    held, info = optimise_pose_graph(graph, kf_z, np.eye(4), depth, method="lm", inlier_probability=None)
    assert info["depth_factors"] == n
    assert np.abs(free[:, 2, 3] - truth[:, 2, 3]).max() > 0.1
    assert np.abs(held[:, 2, 3] - truth[:, 2, 3]).max() < 0.03


def _drifted_survey(n_leg=12, legs=4, spacing=2.0, step=0.5, yaw_drift=2e-4, seed=0):
    """Camera poses (down-looking, heading along +-x) of a lawn-mower survey and an estimate whose yaw drifts
    ``yaw_drift`` rad a keyframe and whose steps carry 1 % noise: the drift the odometry edges' sigmas allow."""
    rng = np.random.default_rng(seed)
    truth = []
    for leg in range(legs):
        for k in range(n_leg):
            x = k * step if leg % 2 == 0 else (n_leg - 1 - k) * step
            truth.append(_camera(x, leg * spacing, 0.0 if leg % 2 == 0 else np.pi).matrix())
        if leg < legs - 1:  # the turn to the next leg
            x = (n_leg - 1) * step if leg % 2 == 0 else 0.0
            truth.append(_camera(x, leg * spacing + spacing / 2, np.pi / 2 if leg % 2 == 0 else -np.pi / 2).matrix())
    truth = np.array(truth)
    est = [truth[0]]
    for a in range(1, len(truth)):
        rel = np.linalg.inv(truth[a - 1]) @ truth[a]
        rel[:3, 3] *= 1.0 + 0.01 * rng.standard_normal()
        est.append(est[-1] @ gtsam.Pose3(gtsam.Rot3.Rz(yaw_drift), np.zeros(3)).matrix() @ rel)
    return truth, np.array(est)


def _revisit(truth, i, j, cfg, error_m=0.0):
    """A verified cross-leg loop as ``verify_loop`` makes it: the measured direction (optionally pushed
    ``error_m`` across it, as matches on a repeated pattern do), the estimate's length, the loop information."""
    T_ij = np.linalg.inv(truth[i]) @ truth[j]
    t = T_ij[:3, 3].copy()
    if error_m:
        across = np.cross(t, T_ij[:3, :3] @ np.array([0.0, 0.0, 1.0]))
        t = t + error_m * across / np.linalg.norm(across)
        t *= np.linalg.norm(T_ij[:3, 3]) / np.linalg.norm(t)
    T_ij[:3, 3] = t
    return LoopClosure(i=i, j=j, T_ij=T_ij, information=loop_information(t, float(np.linalg.norm(t)), cfg, T_ij[:3, :3]),
                       inliers=100, appearance=1.0)


def _ate(est, truth):
    return float(np.sqrt(np.mean(np.sum((est[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1))))


def test_a_loop_whose_direction_is_wrong_is_dropped_and_cannot_wreck_the_map():
    """Six true cross-leg loops and two whose measured direction puts the revisit 0.9 m aside (the 5-minute
    survey's worst true-place loops were 0.85-1.04 m off): with the consistency check the two are dropped and
    the ATE stays within 10 % of the ATE with the true loops alone; without it the ATE grows several-fold."""
    truth, est = _drifted_survey()
    cfg = LoopConfig()
    n_leg, n = 12, len(truth)
    leg = lambda k, i: k * (n_leg + 1) + i  # noqa: E731  keyframe i of leg k (13 keyframes a leg with its turn)
    pairs = [(leg(0, i), leg(1, n_leg - 1 - i)) for i in (2, 6, 9)] + [(leg(1, i), leg(2, n_leg - 1 - i)) for i in (3, 8)]
    pairs += [(leg(2, 5), leg(3, n_leg - 1 - 5))]
    good = [_revisit(truth, i, j, cfg) for i, j in pairs]
    bad = [_revisit(truth, leg(0, 4), leg(1, n_leg - 1 - 4), cfg, error_m=0.9),
           _revisit(truth, leg(2, 9), leg(3, n_leg - 1 - 9), cfg, error_m=0.9)]
    assert max(lc.j for lc in good + bad) < n
    ids = list(range(n))
    ate_good = _ate(optimise_pose_graph(build_pose_graph(ids, est, good, imu=True), None, np.eye(4), None, method="lm")[0], truth)
    graph = build_pose_graph(ids, est, good + bad, imu=True)
    robust, info = optimise_pose_graph(graph, None, np.eye(4), None, method="lm")
    wrecked, _ = optimise_pose_graph(graph, None, np.eye(4), None, method="lm", inlier_probability=None)
    assert sorted(map(tuple, info["rejected_loops"])) == sorted((lc.i, lc.j) for lc in bad), info["rejected_loops"]
    assert _ate(robust, truth) <= 1.1 * ate_good, (_ate(robust, truth), ate_good)
    assert _ate(wrecked, truth) > 2.0 * ate_good, (_ate(wrecked, truth), ate_good)
