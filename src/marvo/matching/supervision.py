"""Ground-truth correspondences from depth + relative pose + intrinsics, for LoFTR's two stages.

Unlike kornia's ``spvs_coarse`` (which drops its own validity mask), points are kept only when they have
depth, land inside the other image and pass a depth-consistency (occlusion) check against the other
view's depth: our synthetic depth is exact, so a mismatch means the point is hidden there.
Conventions: ``T_0to1 (B, 4, 4)`` maps camera-0 points into camera 1 (``X1 = R X0 + t``); depth is
z-depth in metres with 0 for "no depth"; pixel centres at integer coordinates.
"""
from __future__ import annotations

import torch
from kornia.geometry.grid import create_meshgrid

#: Warped points get this coordinate when invalid, so every "inside the window" test rejects them.
INVALID = -1e6


@torch.no_grad()
def warp_points(
    pts0: torch.Tensor,
    depth0: torch.Tensor,
    depth1: torch.Tensor,
    T_0to1: torch.Tensor,
    K0: torch.Tensor,
    K1: torch.Tensor,
    rel_tol: float = 0.05,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp pixels of image 0 into image 1.

    Args:
        pts0: (B, N, 2) x y pixels of image 0.
        depth0, depth1: (B, H, W) z-depth in metres, 0 where unknown.
        T_0to1: (B, 4, 4); K0, K1: (B, 3, 3).
        rel_tol: largest relative difference between the warped point's depth and image 1's depth there.
    Returns:
        valid (B, N) bool, warped (B, N, 2) x y pixels of image 1 (INVALID where not valid).
    """
    B, N, _ = pts0.shape
    H0, W0 = depth0.shape[1:]
    H1, W1 = depth1.shape[1:]
    idx0 = pts0.round().long()
    inside0 = (idx0[..., 0] >= 0) & (idx0[..., 0] < W0) & (idx0[..., 1] >= 0) & (idx0[..., 1] < H0)
    flat0 = (idx0[..., 1].clamp(0, H0 - 1) * W0 + idx0[..., 0].clamp(0, W0 - 1))
    z0 = torch.gather(depth0.reshape(B, -1), 1, flat0) * inside0
    homog = torch.cat([pts0, torch.ones_like(pts0[..., :1])], -1) * z0[..., None]
    cam0 = torch.linalg.solve(K0, homog.transpose(1, 2))  # (B, 3, N)
    cam1 = T_0to1[:, :3, :3] @ cam0 + T_0to1[:, :3, 3:]
    z1_computed = cam1[:, 2]
    proj = (K1 @ cam1).transpose(1, 2)
    warped = proj[..., :2] / proj[..., 2:].clamp(min=1e-6)
    idx1 = warped.round().long()
    inside1 = (idx1[..., 0] >= 0) & (idx1[..., 0] < W1) & (idx1[..., 1] >= 0) & (idx1[..., 1] < H1)
    flat1 = (idx1[..., 1].clamp(0, H1 - 1) * W1 + idx1[..., 0].clamp(0, W1 - 1))
    z1_seen = torch.gather(depth1.reshape(B, -1), 1, flat1)
    consistent = (z1_seen - z1_computed).abs() < rel_tol * z1_computed.abs()
    valid = (z0 > 0) & (z1_computed > 1e-6) & inside1 & (z1_seen > 0) & consistent
    warped = torch.where(valid[..., None], warped, torch.full_like(warped, INVALID))
    return valid, warped


def grid_points(h: int, w: int, stride: int, batch: int, device) -> torch.Tensor:
    """(batch, h*w, 2) pixel positions of a stride-``stride`` grid's cells, row-major."""
    grid = create_meshgrid(h, w, normalized_coordinates=False, device=device).reshape(1, h * w, 2)
    return (grid * stride).expand(batch, h * w, 2)


@torch.no_grad()
def coarse_supervision(
    depth0: torch.Tensor,
    depth1: torch.Tensor,
    T_0to1: torch.Tensor,
    K0: torch.Tensor,
    K1: torch.Tensor,
    hw0_c: tuple[int, int],
    hw1_c: tuple[int, int],
    stride: int = 8,
    rel_tol: float = 0.05,
) -> dict[str, torch.Tensor]:
    """Coarse ground truth: cell i of image 0 matches cell j of image 1 when each warps to the other
    (mutual nearest cell), both ways valid.

    Returns conf_matrix_gt (B, L, S) in {0, 1}; spv_b_ids, spv_i_ids, spv_j_ids (M,) the matches (one
    dummy (0, 0, 0) when there are none, as kornia's trainer expects); spv_w_pt0_i (B, L, 2) image-0
    cells warped into image 1 (INVALID where not valid); spv_pt1_i (B, S, 2) image-1 cell positions.
    """
    B = depth0.shape[0]
    (h0, w0), (h1, w1) = hw0_c, hw1_c
    device = depth0.device
    pt0 = grid_points(h0, w0, stride, B, device)
    pt1 = grid_points(h1, w1, stride, B, device)
    T_1to0 = torch.linalg.inv(T_0to1)
    valid0, w_pt0 = warp_points(pt0, depth0, depth1, T_0to1, K0, K1, rel_tol)
    valid1, w_pt1 = warp_points(pt1, depth1, depth0, T_1to0, K1, K0, rel_tol)

    def nearest_cell(w_pt, valid, h, w):
        c = (w_pt / stride).round().long()
        ok = valid & (c[..., 0] >= 0) & (c[..., 0] < w) & (c[..., 1] >= 0) & (c[..., 1] < h)
        return torch.where(ok, c[..., 1] * w + c[..., 0], torch.zeros_like(c[..., 0])), ok

    j_of_i, ok0 = nearest_cell(w_pt0, valid0, h1, w1)  # (B, L)
    i_of_j, ok1 = nearest_cell(w_pt1, valid1, h0, w0)  # (B, S)
    loop = torch.gather(i_of_j, 1, j_of_i)
    loop_ok = torch.gather(ok1, 1, j_of_i)
    arange = torch.arange(h0 * w0, device=device)[None]
    mutual = ok0 & loop_ok & (loop == arange)

    conf_gt = torch.zeros(B, h0 * w0, h1 * w1, device=device)
    b_ids, i_ids = torch.where(mutual)
    j_ids = j_of_i[b_ids, i_ids]
    conf_gt[b_ids, i_ids, j_ids] = 1.0
    if len(b_ids) == 0:
        b_ids = i_ids = j_ids = torch.zeros(1, dtype=torch.long, device=device)
    return {
        "conf_matrix_gt": conf_gt,
        "spv_b_ids": b_ids,
        "spv_i_ids": i_ids,
        "spv_j_ids": j_ids,
        "spv_w_pt0_i": w_pt0,
        "spv_pt1_i": pt1,
    }


@torch.no_grad()
def fine_supervision(
    spv_w_pt0_i: torch.Tensor,
    spv_pt1_i: torch.Tensor,
    b_ids: torch.Tensor,
    i_ids: torch.Tensor,
    j_ids: torch.Tensor,
    stride_f: int = 2,
    window: int = 5,
) -> torch.Tensor:
    """(M, 2) fine ground truth: offset of the true match from cell j's centre, in units of the fine
    window's half-width (|value| > 1 means outside the window, and invalid points are far outside)."""
    radius = window // 2
    return (spv_w_pt0_i[b_ids, i_ids] - spv_pt1_i[b_ids, j_ids]) / stride_f / radius
