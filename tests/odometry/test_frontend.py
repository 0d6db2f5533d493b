"""Front-end geometry on exact synthetic correspondences: known-rotation translation, pure rotation,
scale ratio between consecutive pairs, coverage, adaptive covariance."""
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from marvo.odometry.estimator import frontend_config
from marvo.geometry.two_view import rotation_from_matches, sampson_px, translation_given_rotation, unit_baseline_depths
from marvo.odometry.frontend import (FrameTrack, FrontendConfig, coverage, rotation_compensated_parallax,
                                    scale_log_ratio)
from marvo.odometry.keyframes import KeyframeLog, adaptive_variance_scale, make_constraint
from marvo.odometry.lie import so3_exp

K = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1.0]])


def _project(X):
    x = X / X[:, 2:]
    return (x @ K.T)[:, :2]


@pytest.fixture
def scene():
    rng = np.random.default_rng(1)
    X = np.c_[rng.uniform(-2, 2, (150, 2)), rng.uniform(3, 5, 150)]
    R = so3_exp(np.array([0.02, -0.01, 0.05]))
    t = np.array([0.3, -0.1, 0.05])
    return X, R, t


def test_translation_given_rotation_recovers_direction_and_sign(scene):
    X, R, t = scene
    k0, k1 = _project(X), _project(X @ R.T + t)
    k1[:20] += 15.0  # outliers
    t_est, inl = translation_given_rotation(k0, k1, R, K, 1.0)
    np.testing.assert_allclose(t_est, t / np.linalg.norm(t), atol=1e-6)
    assert inl[20:].all() and not inl[:20].any()
    assert sampson_px(k0[20:], k1[20:], R, t_est, K).max() < 1e-6


def test_rotation_from_matches_and_parallax(scene):
    X, R, _ = scene
    k0, k1 = _project(X), _project(X @ R.T)  # no translation: all parallax is rotation
    R_est, inl = rotation_from_matches(k0, k1, K, 1.0)
    np.testing.assert_allclose(R_est, R, atol=1e-6)
    assert inl.all()
    assert rotation_compensated_parallax(k0, k1, R_est, K) < 1e-6
    assert rotation_compensated_parallax(k0, k1, np.eye(3), K) > 1.0


def test_scale_ratio_from_two_pairs(scene):
    """Pair (i, j) then pair (j, k) with a 2.5x longer baseline: the log-ratio is log 2.5."""
    X_i, R, t = scene
    X_j = X_i @ R.T + t
    R2, t2 = so3_exp(np.array([0.0, 0.01, -0.02])), 2.5 * np.array([0.25, 0.1, 0.0])
    X_k = X_j @ R2.T + t2
    ki, kj, kk = _project(X_i), _project(X_j), _project(X_k)
    u1 = t / np.linalg.norm(t)
    _, d_j_first, ok1 = unit_baseline_depths(ki, kj, R, u1, K)
    u2 = t2 / np.linalg.norm(t2)
    d_j_second, _, ok2 = unit_baseline_depths(kj, kk, R2, u2, K)
    got = scale_log_ratio(kj[ok1], d_j_first[ok1], kj[ok2], d_j_second[ok2], 1.0, 8)
    assert got is not None
    ratio, sigma = got
    expected = np.log(np.linalg.norm(t2) / np.linalg.norm(t))
    assert ratio == pytest.approx(expected, abs=1e-6)
    assert 0 < sigma <= 0.011
    # noise-free points agree exactly, so the sigma is the floor asked for
    assert scale_log_ratio(kj[ok1], d_j_first[ok1], kj[ok2], d_j_second[ok2], 1.0, 8)[1] == pytest.approx(0.01)
    assert scale_log_ratio(kj[ok1], d_j_first[ok1], kj[ok2], d_j_second[ok2], 1.0, 8, 0.003)[1] == pytest.approx(0.003)


def _ratio_through_keyframes(scene, inlier_confidence, frontend_cfg):
    """(log ratio, sigma) that ``make_constraint`` gives keyframe k after keyframe j, pairs (i, j) and (j, k) of
    the scene (exact matches, the second baseline 2.5x the first), both tracks with ``inlier_confidence``."""
    X_i, R, t = scene
    X_j = X_i @ R.T + t
    R2, t2 = so3_exp(np.array([0.0, 0.01, -0.02])), 2.5 * np.array([0.25, 0.1, 0.0])
    ki, kj, kk = _project(X_i), _project(X_j), _project(X_j @ R2.T + t2)
    kf = KeyframeLog()
    for k, (a, b, R_, t_) in enumerate([(ki, kj, R, t), (kj, kk, R2, t2)], start=1):
        track = FrameTrack(state="ok", R=R_, t=t_ / np.linalg.norm(t_), kf_points=a, frame_points=b, parallax_px=30.0,
                           inlier_confidence=inlier_confidence, coverage=0.5, num_inliers=len(a))
        cons = make_constraint(track, k - 1, k, kf, K, frontend_cfg)
    assert cons.log_ratio == pytest.approx(np.log(np.linalg.norm(t2) / np.linalg.norm(t)), abs=1e-6)
    return cons.log_ratio, cons.ratio_sigma, cons.variance_scale


def test_a_learned_scale_ratio_between_weak_pairs_is_trusted_less(scene):
    """For a learned matcher the floor of a ratio's sigma holds for pairs at the reference variance scale and
    grows in proportion to the two pairs' mean variance scale above it (fewer, weaker matches); the ratio itself
    does not change. Classical matchers keep their fixed floor."""
    cfg = frontend_config(SimpleNamespace(name="marvo"))
    assert cfg.ratio_sigma_reference_variance > 0
    _, strong, var_strong = _ratio_through_keyframes(scene, 600.0, cfg)
    assert var_strong <= cfg.ratio_sigma_reference_variance
    assert strong == pytest.approx(cfg.min_ratio_sigma)
    _, weak, var_weak = _ratio_through_keyframes(scene, 15.0, cfg)
    assert var_weak == pytest.approx(adaptive_variance_scale(15.0, 0.5))
    assert weak == pytest.approx(cfg.min_ratio_sigma * var_weak / cfg.ratio_sigma_reference_variance)
    _, fixed, _ = _ratio_through_keyframes(scene, 15.0, replace(cfg, ratio_sigma_reference_variance=0.0))
    assert fixed == pytest.approx(cfg.min_ratio_sigma)
    _, classical, _ = _ratio_through_keyframes(scene, 15.0, frontend_config(SimpleNamespace(name="orb")))
    assert classical == pytest.approx(FrontendConfig().min_ratio_sigma)


def test_scale_ratio_from_pairs_that_share_no_point_takes_the_nearby_depth():
    """Two pairs that matched different seabed points of keyframe j (none within the match radius, as in
    turbid water): no ratio from shared points, the true one (2.5x) from the nearest points' depths within the
    fallback radius, since a seabed's depth varies little between neighbours; none where even that is too
    tight."""
    g = np.linspace(-1.5, 1.5, 16)
    first = np.array([(x, y) for x in g for y in g])
    second = first + (g[1] - g[0]) / 2  # the points between the first pair's: about 4 px from each
    plane = lambda xy: np.c_[xy, 4.0 + 0.1 * xy[:, 0] - 0.05 * xy[:, 1]]  # a gently sloping seabed in camera j
    X_j1, X_j2 = plane(first), plane(second)
    R1, t1 = so3_exp(np.array([0.01, 0.02, -0.01])), np.array([0.2, -0.05, 0.02])
    R2, t2 = so3_exp(np.array([0.0, 0.01, -0.02])), 2.5 * np.array([0.25, 0.1, 0.0])
    # pair (i, j): camera i sees X_j1 at R1^T (X_j1 - t1); pair (j, k): camera k sees X_j2 at R2 X_j2 + t2
    ki = _project((X_j1 - t1) @ R1)
    _, d_j_first, ok1 = unit_baseline_depths(ki, _project(X_j1), R1, t1 / np.linalg.norm(t1), K)
    d_j_second, _, ok2 = unit_baseline_depths(_project(X_j2), _project(X_j2 @ R2.T + t2), R2, t2 / np.linalg.norm(t2), K)
    pj1, pj2 = _project(X_j1)[ok1], _project(X_j2)[ok2]
    assert cKDTree(pj1).query(pj2)[0].min() > 3.0
    expected = np.log(np.linalg.norm(t2) / np.linalg.norm(t1))
    assert scale_log_ratio(pj1, d_j_first[ok1], pj2, d_j_second[ok2], 1.0, 8) is None
    got = scale_log_ratio(pj1, d_j_first[ok1], pj2, d_j_second[ok2], 1.0, 8, fallback_px=6.0)
    assert got is not None and got[0] == pytest.approx(expected, abs=0.01)
    assert scale_log_ratio(pj1, d_j_first[ok1], pj2, d_j_second[ok2], 1.0, 8, fallback_px=2.0) is None


def test_coverage_and_adaptive_covariance():
    pts = np.array([[1.0, 1.0], [159.0, 119.0]])
    assert coverage(pts, 160, 120, (8, 6)) == pytest.approx(2 / 48)
    assert coverage(np.zeros((0, 2)), 160, 120, (8, 6)) == 0.0
    # inversely proportional to the inlier count and the coverage, within bounds
    assert adaptive_variance_scale(150.0, 0.5) == pytest.approx(1.0)
    assert adaptive_variance_scale(75.0, 0.5) == pytest.approx(2.0)
    assert adaptive_variance_scale(150.0, 0.25) == pytest.approx(2.0)
    assert adaptive_variance_scale(1.0, 0.0) == 400.0


class _NoMatcher:
    name = "stub"


def _fly(tracker, rate_px_s, seconds=10.0, frame_dt=0.1, still_s=0.0):
    """Offer frames at ``frame_dt`` to ``tracker``, each with parallax ``rate_px_s`` x the time since its keyframe
    (none during the first ``still_s``); returns (matched frame times, keyframe parallaxes in px)."""
    tracker.set_keyframe(None, 0.0, 0)
    matched, kf_parallax = [], []
    for i in range(1, int(round(seconds / frame_dt)) + 1):
        t = i * frame_dt
        if not tracker.wants_match(t, "ok"):
            continue
        matched.append(t)
        moving = max(0.0, t - max(tracker.kf_time, still_s))
        track = FrameTrack(state="ok", parallax_px=rate_px_s * moving + 0.1, num_inliers=200)
        if tracker.keyframe_due(track, t):
            kf_parallax.append(track.parallax_px)
            tracker.set_keyframe(None, t, len(kf_parallax), last_track=track)
    return matched, kf_parallax


def test_a_skipping_front_end_matches_once_per_keyframe():
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    cfg = FrontendConfig(max_skipped_frames=5)  # keyframe bound: 5 % of 320 px = 16 px
    # 37 px/s at 10 Hz: 14.9 px at the 4th frame after a keyframe, short of the bound; 18.6 px at the 5th
    matched, kf_parallax = _fly(KeyframeTracker(_NoMatcher(), K, 320, 240, cfg), 37.0, still_s=1.0)
    steady = kf_parallax[3:]
    assert len(steady) >= 12 and all(abs(p - 18.6) < 0.05 for p in steady)
    # a still start is matched every 6th frame, not every frame, and each keyframe costs one match after it
    assert len([t for t in matched if t <= 1.0]) <= 3  # 0.1 s, the 6th frame after it and the 1 s keyframe
    assert len(matched) <= len(kf_parallax) + 4
    # a frame that is not ok is never skipped; max_skipped_frames 0 matches every frame
    tr = KeyframeTracker(_NoMatcher(), K, 320, 240, cfg)
    _fly(tr, 37.0, seconds=0.5)
    assert tr.wants_match(0.6, "degraded")
    every = KeyframeTracker(_NoMatcher(), K, 320, 240, FrontendConfig())
    matched, kf_parallax = _fly(every, 37.0, seconds=5.0)
    assert len(matched) == 50 and all(abs(p - 18.6) < 0.05 for p in kf_parallax[1:])


class _Grid(_NoMatcher):
    """A detector-free matcher working at 320x240: its keypoint grid is 8 px there, 16 px at 640x480."""

    def keypoint_grid_px(self, width, height):
        return 8.0 * width / 320


def test_detector_free_matchers_widen_the_scale_ratio_association():
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    assert KeyframeTracker(_Grid(), K, 640, 480).cfg.ratio_match_px == 8.0
    assert KeyframeTracker(_NoMatcher(), K, 640, 480).cfg.ratio_match_px == FrontendConfig().ratio_match_px


def test_the_subpixel_refinement_grows_with_the_matchers_grid():
    """A 640x480 dive matched at 320x240 has a 16 px grid: twice the window and the shift of 320x240 input."""
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    base = FrontendConfig()
    small, large = KeyframeTracker(_Grid(), K, 320, 240).cfg, KeyframeTracker(_Grid(), K, 640, 480).cfg
    assert (small.subpixel_window_px, small.subpixel_max_shift_px) == (base.subpixel_window_px, base.subpixel_max_shift_px)
    assert large.subpixel_window_px == 2 * base.subpixel_window_px + 1  # odd, as Lucas-Kanade's window is centred
    assert large.subpixel_max_shift_px == 2 * base.subpixel_max_shift_px
    off = KeyframeTracker(_Grid(), K, 640, 480, FrontendConfig(subpixel_window_px=0))
    assert not off.refine and off.cfg.subpixel_window_px == 0


def test_a_start_over_a_flat_seabed_is_not_read_as_still():
    """3 cm of sideways motion 2.9 m over a plane (about 2.5 px of flow at f = 240 px): a homography of pure
    rotation explains it, so without the gyro's rotation the pair looks still; with it, the parallax stays
    and the pair is low-parallax (rotation only), not stationary."""
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    Kc = np.array([[240.0, 0, 159.5], [0, 240.0, 119.5], [0, 0, 1.0]])
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-1.9, 1.9, (300, 1)), rng.uniform(-1.4, 1.4, (300, 1)), np.full((300, 1), 2.9)]
    t = np.array([0.03, 0.0, 0.0])
    k0, k1 = _project_with(Kc, X), _project_with(Kc, X - t)
    cfg = FrontendConfig()
    tr = KeyframeTracker(_NoMatcher(), Kc, 320, 240, cfg)
    conf = np.ones(len(k0))
    blind = tr.pose(k0, k1, conf)
    assert blind.model == "rotation" and blind.parallax_px < cfg.stationary_parallax_px  # what the gyro fixes
    seen = tr.pose(k0, k1, conf, R_prior=np.eye(3))
    assert seen.model == "rotation" and seen.rotation_from_prior and seen.t is None
    assert seen.parallax_px == pytest.approx(240.0 * 0.03 / 2.9, rel=0.05)
    assert seen.parallax_px > cfg.stationary_parallax_px
    still = tr.pose(k0, k0 + rng.normal(0, 0.05, k0.shape), conf, R_prior=np.eye(3))
    assert still.parallax_px < cfg.stationary_parallax_px  # a camera that did not move still reads as still


def _project_with(Kc, X):
    x = X / X[:, 2:]
    return (x @ Kc.T)[:, :2]


def test_degraded_tracks_make_keyframes_and_block_skipping_only_when_configured():
    from marvo.odometry.frontend import KeyframeTracker

    degraded = FrameTrack(state="degraded", parallax_px=2.0, num_inliers=30)
    strict = KeyframeTracker(_NoMatcher(), K, 320, 240, FrontendConfig(max_skipped_frames=3, kf_when_degraded=True,
                                                                       skip_after_degraded=False))
    lenient = KeyframeTracker(_NoMatcher(), K, 320, 240, FrontendConfig(max_skipped_frames=3, kf_when_degraded=False,
                                                                        skip_after_degraded=True))
    for tr in (strict, lenient):
        tr.set_keyframe(None, 0.0, 0)
        tr.set_keyframe(None, 1.0, 1, last_track=FrameTrack(state="ok", parallax_px=10.0))  # 10 px/s: far from 16
    assert strict.keyframe_due(degraded, 1.2) and not lenient.keyframe_due(degraded, 1.2)
    assert strict.wants_match(1.3, "degraded") and not lenient.wants_match(1.3, "degraded")
    # a lost track always makes a keyframe and is never skipped past
    lost = FrameTrack(state="lost")
    assert lenient.keyframe_due(lost, 1.4) and lenient.wants_match(1.5, "lost")


def test_a_learned_matcher_takes_the_learned_front_end_settings():
    from marvo.odometry.config import OdometryConfig
    from marvo.odometry.estimator import frontend_config

    class Learned:
        name = "marvo"

    default = frontend_config(Learned())
    assert (default.max_skipped_frames, default.kf_when_degraded, default.skip_after_degraded) == (3, False, True)
    classical = frontend_config(_NoMatcher())
    assert (classical.max_skipped_frames, classical.kf_when_degraded, classical.skip_after_degraded) == (0, True, False)
    assert frontend_config(Learned(), OdometryConfig()) == default
    assert (default.min_ratio_sigma, classical.min_ratio_sigma) == (0.003, 0.01)  # learned scale ratios: own floor


def test_learned_settings_read_from_yaml(tmp_path):
    from marvo.odometry.config import read_config
    from marvo.odometry.estimator import frontend_config

    class Learned:
        name = "marvo"

    path = tmp_path / "c.yaml"
    path.write_text("learned:\n  kf_when_degraded: true\n  skip_after_degraded: false\n")
    cfg = frontend_config(Learned(), read_config(path))
    assert cfg.kf_when_degraded and not cfg.skip_after_degraded


def test_the_matches_measure_the_yaw_the_gyro_got_wrong():
    """A down-looking camera 3 m over a rough seabed moves 0.2 m and turns 2 deg about the world's up; the gyro
    says 2.15 deg (a yaw bias). With the up axis the track's rotation comes back to the true one within
    0.02 deg (0.3 px noise on 270 inliers gives about 0.01 deg), with a sigma that covers the error; without
    it the gyro's 0.15 deg stay."""
    from marvo.geometry.pose import rotation_angle_deg
    from marvo.geometry.two_view import _axis_rotation
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    Kc = np.array([[240.0, 0, 159.5], [0, 240.0, 119.5], [0, 0, 1.0]])
    rng = np.random.default_rng(4)
    X = np.c_[rng.uniform(-1.9, 1.9, (300, 1)), rng.uniform(-1.4, 1.4, (300, 1)), 3.0 + rng.uniform(-0.2, 0.2, (300, 1))]
    up = np.array([0.05, -0.03, -1.0]) / np.linalg.norm([0.05, -0.03, -1.0])  # world up in the keyframe's camera
    R_true = _axis_rotation(up, np.radians(2.0))  # X1 = R X0 + t
    t = np.array([0.2, 0.02, 0.0])
    k0 = _project_with(Kc, X)
    k1 = _project_with(Kc, X @ R_true.T + t) + rng.normal(0, 0.3, (300, 2))
    k1[:30] += rng.uniform(-20, 20, (30, 2))  # outliers
    R_gyro = R_true @ _axis_rotation(up, np.radians(0.15))
    tr = KeyframeTracker(_NoMatcher(), Kc, 320, 240, FrontendConfig())
    conf = np.ones(len(k0))
    held = tr.pose(k0, k1, conf, R_prior=R_gyro)
    assert held.yaw_sigma is None and rotation_angle_deg(held.R @ R_true.T) == pytest.approx(0.15, abs=1e-9)
    seen = tr.pose(k0, k1, conf, R_prior=R_gyro, up_kf=up)
    err = rotation_angle_deg(seen.R @ R_true.T)
    assert err < 0.02 and err < 3 * np.degrees(seen.yaw_sigma) and np.degrees(seen.yaw_sigma) < 0.03
    np.testing.assert_allclose(seen.yaw_axis, up)
    assert seen.num_inliers >= 260 and seen.rotation_from_prior  # roll and pitch are still the gyro's
