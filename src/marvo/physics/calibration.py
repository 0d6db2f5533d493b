"""How the water draws compare with the real-photo fits of ``reference/water.md``.

``python -m marvo.physics.calibration [N] [SEED]`` draws N water bodies (types drawn uniformly) and prints
a markdown table of the draws' 10th/50th/90th percentiles beside the Sea-thru figures, the beta_D shape
solved through the Sea-thru medians, and the median beta_D per Jerlov type at 2, 5 and 12 m (N/8 draws per type). docs/physics.md quotes its output.
"""
from __future__ import annotations

import sys

import numpy as np

from marvo.physics.water import JERLOV_TYPES, fit_through_medians, sample_water

#: water.md: median [p10, p90] of Sea-thru fits on 107 real photo sets (None where not published).
REAL_PHOTO_FITS = {
    "beta_D at 2 m": [(0.61, 0.32, 1.26), (0.34, 0.15, 1.02), (0.36, 0.17, 0.96)],
    "beta_D at 7 m": [(0.155, None, None), (0.097, None, None), (0.102, None, None)],
    "beta_D at 12 m": [(0.09, None, None), (0.06, None, None), (0.06, None, None)],
    "beta_B": [(0.03, 0.0008, 0.60), (0.054, 0.02, 0.40), (0.063, 0.03, 0.34)],
    "B_inf": [(0.37, 0.0, 1.0), (1.0, 0.32, None), (1.0, 0.29, None)],
}


def draw_percentiles(n: int = 4000, seed: int = 0) -> dict[str, np.ndarray]:
    """``(3 percentiles p10/p50/p90, 3 channels)`` per quantity of ``REAL_PHOTO_FITS`` over ``n`` draws."""
    rng = np.random.default_rng(seed)
    draws = [sample_water(rng) for _ in range(n)]
    values = {
        "beta_D at 2 m": [w.beta_D(2.0) for w in draws],
        "beta_D at 7 m": [w.beta_D(7.0) for w in draws],
        "beta_D at 12 m": [w.beta_D(12.0) for w in draws],
        "beta_B": [w.beta_B for w in draws],
        "B_inf": [w.B_inf for w in draws],
    }
    return {k: np.percentile(np.array(v), [10, 50, 90], axis=0) for k, v in values.items()}


def type_medians(n: int = 500, seed: int = 0) -> dict[str, np.ndarray]:
    """Median ``beta_D`` at 2, 5 and 12 m per Jerlov type: ``(3 ranges, 3 channels)``."""
    out = {}
    for name in JERLOV_TYPES:
        rng = np.random.default_rng(seed)
        draws = [sample_water(rng, name) for _ in range(n)]
        out[name] = np.median([w.beta_D(np.array([2.0, 5.0, 12.0])) for w in draws], axis=0)
    return out


def _real(med, lo, hi) -> str:
    if lo is None and hi is None:
        return f"{med:.4g}"
    return f"{med:.4g} [{lo:.4g}-{'' if hi is None else f'{hi:.4g}'}]"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    n, seed = (int(args[0]) if args else 4000), (int(args[1]) if len(args) > 1 else 0)
    print(f"| quantity | channel | draws p10 / p50 / p90 (n={n}, seed={seed}) | real fits median [p10-p90] |")
    print("|---|---|---|---|")
    for key, table in draw_percentiles(n, seed).items():
        for c, channel in enumerate("RGB"):
            med, lo, hi = REAL_PHOTO_FITS[key][c]
            print(f"| {key} | {channel} | {' / '.join(f'{v:.4g}' for v in table[:, c])} | {_real(med, lo, hi)} |")
    print()
    print("| channel | a | b (1/m) | c | median fit a exp(b z) + c at 2 / 7 / 12 m |")
    print("|---|---|---|---|---|")
    for channel, (a, b, c) in zip("RGB", fit_through_medians()):
        at = " / ".join(f"{a * np.exp(b * z) + c:.3g}" for z in (2.0, 7.0, 12.0))
        print(f"| {channel} | {a:.4g} | {b:.4g} | {c:.4g} | {at} |")
    print()
    print("| type | Jerlov beta (R G B) | median beta_D at 2 m | at 5 m | at 12 m |")
    print("|---|---|---|---|---|")
    for name, m in type_medians(max(n // 8, 1), seed).items():
        cells = [" ".join(f"{v:.3f}" for v in row) for row in (JERLOV_TYPES[name], *m)]
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
