"""How realistic the renders look against real underwater photographs (``sim.realism``).

``python -m marvo.commands.realism [PHOTO_GLOB]`` prints a markdown table of local contrast p10/p50/p90 per
water group beside that of the photographs (default: the EUVP underwater set in ``../shared/data``, from
the current folder), plus the largest per-channel frame mean.
``python -m marvo.commands.realism --lighting OUT [PHOTO_GLOB]`` prints ``sim.realism.lighting_table``: short
dives (written under OUT) per water group and lighting, with contrast, colour and clipped shares.
"""
from __future__ import annotations

import glob
import sys

import numpy as np

from marvo.sim.realism import contrast_table

DEFAULT_PHOTOS = "../shared/data/underwater_euvp/A/*"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--lighting"]:
        from marvo.sim.realism import lighting_lines, lighting_table

        if len(args) < 2:
            print("usage: python -m marvo.commands.realism --lighting OUT_FOLDER [PHOTO_GLOB]", file=sys.stderr)
            return 2
        photos = sorted(glob.glob(args[2] if len(args) > 2 else DEFAULT_PHOTOS))
        print("\n".join(lighting_lines(lighting_table(args[1], photos))))
        return 0
    photos = sorted(glob.glob(args[0] if args else DEFAULT_PHOTOS))
    rows, brightest = contrast_table(photos)
    print("| frames | local contrast p10 / p50 / p90 | largest channel mean (of 255) |")
    print("|---|---|---|")
    for label, values in rows.items():
        p = np.percentile(values, [10, 50, 90])
        top = f"{brightest[label]:.0f}" if label in brightest else "-"
        print(f"| {label} ({len(values)}) | {p[0]:.1f} / {p[1]:.1f} / {p[2]:.1f} | {top} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
