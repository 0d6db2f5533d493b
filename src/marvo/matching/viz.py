"""Draw matches side by side for a person to look at (matplotlib, written atomically)."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from marvo.io.atomic import atomic_write_bytes
from marvo.matching.base import to_float_rgb


def draw_matches(image0, image1, matches: dict, path: str | Path, title: str = "", max_lines: int = 400,
                 inliers: np.ndarray | None = None) -> None:
    """Write a PNG with both images and up to ``max_lines`` match lines, coloured by confidence (or
    green/red by ``inliers``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = to_float_rgb(image0), to_float_rgb(image1)
    h = max(a.shape[0], b.shape[0])
    canvas = np.zeros((h, a.shape[1] + b.shape[1], 3), np.float32)
    canvas[: a.shape[0], : a.shape[1]] = a
    canvas[: b.shape[0], a.shape[1]:] = b
    k0, k1, conf = matches["keypoints0"], matches["keypoints1"], matches["confidence"]
    order = np.argsort(-conf)[:max_lines]
    fig = plt.figure(figsize=(canvas.shape[1] / 100, canvas.shape[0] / 100 + 0.3), dpi=100)
    ax = fig.add_axes([0, 0, 1, canvas.shape[0] / (canvas.shape[0] + 30)])
    ax.imshow(canvas)
    ax.set_axis_off()
    cmap = plt.get_cmap("viridis")
    for i in order:
        colour = (("lime" if inliers[i] else "red") if inliers is not None else cmap(float(conf[i])))
        ax.plot([k0[i, 0], k1[i, 0] + a.shape[1]], [k0[i, 1], k1[i, 1]], "-", color=colour, lw=0.6, alpha=0.8)
    fig.suptitle(title or f"{len(k0)} matches", fontsize=9, y=0.995)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
