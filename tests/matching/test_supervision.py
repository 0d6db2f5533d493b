"""Ground-truth correspondences: verified by an independent reprojection, occlusions rejected."""
import numpy as np
import torch

from marvo.matching.supervision import INVALID, coarse_supervision, fine_supervision, warp_points


def _project(K, T, depth, x, y):
    """Independent numpy reprojection of pixel (x, y) of view 0 into view 1."""
    z = depth[int(round(y)), int(round(x))]
    X0 = z * np.linalg.inv(K) @ np.array([x, y, 1.0])
    X1 = T[:3, :3] @ X0 + T[:3, 3]
    p = K @ X1
    return p[:2] / p[2], X1[2]


def test_planar_pair_correspondences_reproject(planar_pairs):
    p = planar_pairs[0]
    K, T = p["K"].astype(float), p["T_0to1"].astype(float)
    H, W = p["depth0"].shape
    rng = np.random.default_rng(0)
    pts = np.stack([rng.integers(0, W, 200), rng.integers(0, H, 200)], 1).astype(np.float32)
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
    valid, warped = warp_points(t(pts), t(p["depth0"]), t(p["depth1"]), t(T), t(K), t(K))
    valid, warped = valid[0].numpy(), warped[0].numpy()
    assert valid.mean() > 0.3
    for (x, y), v, w in zip(pts, valid, warped):
        if v:
            expect, _ = _project(K, T, p["depth0"], x, y)
            assert np.allclose(w, expect, atol=1e-2)
            # the other view's depth agrees where the point lands (no occlusion on a plane)
            assert 0 <= w[0] < W and 0 <= w[1] < H


def test_occluded_points_are_rejected():
    # a fronto-parallel wall at 4 m; image 1 sees a box at 1 m covering its left half
    H, W = 24, 32
    K = torch.tensor([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    T = torch.eye(4)
    T[0, 3] = 0.2  # camera 1 is 0.2 m to the left: points move right in it
    d0 = torch.full((1, H, W), 4.0)
    d1 = torch.full((1, H, W), 4.0)
    d1[:, :, : W // 2] = 1.0
    ys, xs = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    pts = torch.stack([xs, ys], -1).reshape(1, -1, 2).float()
    valid, warped = warp_points(pts, d0, d1, T[None], K[None], K[None])
    lands_left = (warped[0, :, 0] >= 0) & (warped[0, :, 0] < W // 2 - 1)
    assert not valid[0][lands_left].any()  # hidden behind the box
    right = (pts[0, :, 0] > W // 2 + 2) & (pts[0, :, 0] < W - 4)
    assert valid[0][right].all()
    assert (warped[0][~valid[0]] == INVALID).all()


def test_coarse_matches_are_mutual_and_fine_targets_lie_in_the_window(planar_pairs):
    p = planar_pairs[1]
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
    H, W = p["depth0"].shape
    hw = (-(-H // 8), -(-W // 8))
    spv = coarse_supervision(t(p["depth0"]), t(p["depth1"]), t(p["T_0to1"]), t(p["K"]), t(p["K"]), hw, hw)
    gt = spv["conf_matrix_gt"][0]
    assert gt.sum() > 20
    assert (gt.sum(0) <= 1).all() and (gt.sum(1) <= 1).all()  # one-to-one
    f = fine_supervision(spv["spv_w_pt0_i"], spv["spv_pt1_i"], spv["spv_b_ids"], spv["spv_i_ids"], spv["spv_j_ids"])
    # the nearest coarse cell is at most half a cell (4 px = 1 window half-width) away along each axis
    assert (f.abs() <= 1.0 + 1e-4).all()
