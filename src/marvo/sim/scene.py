"""The procedural seafloor: an unbounded heightfield with relief, rocks, sand ripples and man-made objects.

World frame: x east, y north, z up, metres; the sea surface is z = 0, so the seabed lies near
z = -seabed_depth_m. Everything is a pure function of the seed: the ground is baked lazily in square
tiles (height, albedo, texture-layer weights on a regular grid) kept in a small LRU cache, so a survey of
any length holds a bounded number of tiles in memory.
"""
from __future__ import annotations

import collections
import functools
from dataclasses import dataclass

import numpy as np

from marvo.sim import objects as obj
from marvo.sim.noise import catmull_rom_upsample, fbm, smoothstep
from marvo.sim.texture import DETAIL_LAYERS

# amplitudes of the terrain terms; their sum bounds the relief and so the ray-marching slab
_RELIEF_LARGE_M = 1.5
_RELIEF_SMALL_M = 0.3
_RIPPLE_M = 0.035
_TALLEST_OBJECT_M = 0.9
_ROCK_CELL_M = 4.0
_OBJECT_CELL_M = 24.0
SLOPE_BLOCK = 16  # cells per side of the blocks of the local slope bound
_COARSE = 4  # smooth fields are evaluated every 4th sample (10 cm) and upsampled

# linear-RGB albedo of each material (before noise and photographic detail)
_MATERIAL_ALBEDO = {
    obj.SAND: (0.62, 0.56, 0.42),
    obj.ROCK: (0.36, 0.34, 0.31),
    obj.PIPE: (0.55, 0.33, 0.16),
    obj.CHAIN: (0.20, 0.17, 0.15),
    obj.FRAME: (0.72, 0.60, 0.12),
}
# weights of the detail layers (gravel, grass, brick) on each man-made material
_MATERIAL_DETAIL = {obj.PIPE: (0.2, 0.0, 0.5), obj.CHAIN: (0.6, 0.0, 0.0), obj.FRAME: (0.1, 0.0, 0.8)}


@dataclass(frozen=True)
class SeabedKind:
    """What a named seabed fixes of the procedural fields (None: drawn as on the ``mixed`` seabed).

    ``sand`` replaces the sandiness field, ``mud`` and ``algae`` their cover; ``rocks`` is the mean rock count
    per 4 m cell and ``rock_radius_m`` their radius range; ``gravel_detail`` the weight of the gravel photograph
    on open ground; ``weed_cover`` how much of the ground's colour the algae replace; ``objects`` keeps the mixed seabed's pipes, chains and frames; ``site`` builds a structure
    the dive starts over (``pipeline``, ``wreck``)."""

    sand: float | None = None
    mud: float | None = None
    algae: float | None = None
    rocks: float | None = None
    rock_radius_m: tuple[float, float] = (0.08, 0.63)
    gravel_detail: float = 0.8
    weed_cover: float = 0.7
    objects: bool = False
    site: str | None = None


#: ``marvo synth dive --seabed``: ``mixed`` is the drawn mosaic of sand, rubble, mud, algae and debris
SEABEDS = {
    "mixed": SeabedKind(objects=True),
    "sand": SeabedKind(sand=1.0, mud=0.0, algae=0.0, rocks=0.1),
    "gravel": SeabedKind(sand=0.0, mud=0.0, algae=0.0, rocks=80.0, rock_radius_m=(0.04, 0.12), gravel_detail=1.0),
    "reef": SeabedKind(sand=0.0, mud=0.0, rocks=40.0, rock_radius_m=(0.15, 0.6)),
    "mud": SeabedKind(sand=0.0, mud=1.0, algae=0.0, rocks=1.5, rock_radius_m=(0.05, 0.2), gravel_detail=0.25),
    "seagrass": SeabedKind(sand=0.0, mud=0.0, algae=1.0, rocks=0.3, weed_cover=0.9),
    "pipeline": SeabedKind(site="pipeline"),
    "wreck": SeabedKind(sand=0.0, rocks=3.0, rock_radius_m=(0.05, 0.3), site="wreck"),
}
_PIPE_PIECE_M = 2.0  # a pipeline is laid in pieces this long, each resting on the ground at its ends
_WRECK_RADIUS_M = 8.0  # a wreck's frames and chains lie within this distance of its site


def check_seabed(name: str) -> SeabedKind:
    """The ``SeabedKind`` called ``name``; an unknown name is a one-line error naming the choices."""
    if name not in SEABEDS:
        from marvo.errors import MarvoError

        raise MarvoError(f"--seabed {name!r} is unknown; use one of {', '.join(SEABEDS)}")
    return SEABEDS[name]


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


def _cell_rng(seed: int, tag: int, i: int, j: int) -> np.random.Generator:
    return np.random.default_rng([seed & 0xFFFFFFFF, tag, i & 0xFFFFFFFF, j & 0xFFFFFFFF])


@dataclass
class Tile:
    """One baked square of ground: grids indexed [row = y, col = x], sample (0, 0) at the tile origin."""

    height: np.ndarray   # (N, N) float32 metres, world z
    albedo: np.ndarray   # (N, N, 3) uint8 linear albedo * 255
    weights: np.ndarray  # (N, N, len(DETAIL_LAYERS)) uint8 detail-layer weights * 255


@dataclass
class GroundWindow:
    """Contiguous grids covering a rectangle of ground, assembled from tiles for one or more views."""

    x0: float
    y0: float
    resolution: float
    height: np.ndarray
    albedo: np.ndarray
    weights: np.ndarray
    hmin: float
    hmax: float

    @functools.cached_property
    def slope_blocks(self) -> np.ndarray:
        """Bound on |grad h| within each SLOPE_BLOCK x SLOPE_BLOCK cell block *and its 8 neighbours*,
        ``(ceil(ny / B), ceil(nx / B))`` float32: a ray step that moves at most one block sideways stays
        where this bound holds, so it can be much longer than the global bound allows on gentle ground."""
        b = SLOPE_BLOCK
        ny, nx = self.height.shape
        gx = np.zeros((ny, nx), np.float32)
        gy = np.zeros((ny, nx), np.float32)
        gx[:, :-1] = np.abs(np.diff(self.height, axis=1))
        gy[:-1, :] = np.abs(np.diff(self.height, axis=0))
        # a cell's bilinear patch uses the differences of its own and the next row / column
        gx[:-1] = np.maximum(gx[:-1], gx[1:])
        gy[:, :-1] = np.maximum(gy[:, :-1], gy[:, 1:])
        by, bx = -(-ny // b), -(-nx // b)
        pad = ((0, by * b - ny), (0, bx * b - nx))
        mx = np.pad(gx, pad).reshape(by, b, bx, b).max(axis=(1, 3))
        my = np.pad(gy, pad).reshape(by, b, bx, b).max(axis=(1, 3))
        block = np.hypot(mx, my) / self.resolution
        padded = np.pad(block, 1, mode="edge")
        return np.max([padded[r:r + by, c:c + bx] for r in range(3) for c in range(3)], axis=0).astype(np.float32)

    def contains(self, xmin: float, xmax: float, ymin: float, ymax: float) -> bool:
        ny, nx = self.height.shape
        return (xmin >= self.x0 and ymin >= self.y0 and xmax <= self.x0 + (nx - 2) * self.resolution
                and ymax <= self.y0 + (ny - 2) * self.resolution)


class Seafloor:
    """A deterministic, unbounded procedural seafloor; ``Seafloor(seed)`` is all the matcher room needs."""

    def __init__(self, seed: int = 0, seabed_depth_m: float = 15.0, tile_size_m: float = 8.0,
                 resolution_m: float = 0.025, cache_tiles: int = 48, seabed: str = "mixed"):
        """``seabed`` names the ground (``SEABEDS``); a structure's seabed has a ``site`` ``(x, y, heading)``
        where a dive starts, over it and along it."""
        self.seed = int(seed)
        self.seabed, self._kind = seabed, check_seabed(seabed)
        self.seabed_depth_m = float(seabed_depth_m)
        self.tile_size_m = float(tile_size_m)
        self.resolution_m = float(resolution_m)
        self.samples_per_tile = int(round(tile_size_m / resolution_m))
        self._cache_tiles = int(cache_tiles)
        self._tiles: collections.OrderedDict[tuple[int, int], Tile] = collections.OrderedDict()
        self._window: GroundWindow | None = None
        rng = np.random.default_rng([self.seed & 0xFFFFFFFF, 99])
        self._ripple_angle = float(rng.uniform(0, np.pi))
        self._ripple_wavelength = float(rng.uniform(0.45, 0.8))
        self.site: tuple[float, float, float] | None = None
        self._site_objects: tuple = ()
        if self._kind.site is not None:
            site_rng = np.random.default_rng([self.seed & 0xFFFFFFFF, 98])
            x, y = site_rng.uniform(-60.0, 60.0, 2)
            self.site = (float(x), float(y), float(site_rng.uniform(-np.pi, np.pi)))
            if self._kind.site == "pipeline":  # one radius for the whole line
                self._pipe_radius = float(np.random.default_rng([self.seed & 0xFFFFFFFF, 97]).uniform(0.2, 0.4))
            if self._kind.site == "wreck":
                self._site_objects = self._wreck(site_rng)

    # ---- the terrain as pure functions of world (x, y) --------------------------------------------
    @property
    def height_bounds(self) -> tuple[float, float]:
        """Lowest and highest possible ground height (world z) anywhere in this scene."""
        relief = _RELIEF_LARGE_M + _RELIEF_SMALL_M + _RIPPLE_M
        return -self.seabed_depth_m - relief - 0.05, -self.seabed_depth_m + relief + _TALLEST_OBJECT_M

    def sandiness(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """1 on open sand (low texture, ripples, no rocks), 0 on rubble ground."""
        if self._kind.sand is not None:
            return np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, self._kind.sand)
        return smoothstep(-0.15, 0.35, fbm(x, y, self.seed * 7 + 1, wavelength=28.0, octaves=3))

    def base_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height without ripples or objects: the smooth relief objects rest on."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        sand = self.sandiness(x, y)
        large = _RELIEF_LARGE_M * fbm(x, y, self.seed * 7 + 2, wavelength=35.0, octaves=4)
        small = _RELIEF_SMALL_M * fbm(x, y, self.seed * 7 + 3, wavelength=5.0, octaves=3) * (1.0 - 0.6 * sand)
        return -self.seabed_depth_m + large + small

    def _ripples(self, x: np.ndarray, y: np.ndarray, sand: np.ndarray, warp: np.ndarray) -> np.ndarray:
        c, s = np.cos(self._ripple_angle), np.sin(self._ripple_angle)
        phase = 2.0 * np.pi * ((c * x + s * y) / self._ripple_wavelength + warp)
        # sharp-crested ripples: a skewed sine, as wave-formed ripples have
        return _RIPPLE_M * sand * (np.sin(phase) + 0.25 * np.sin(2.0 * phase + 0.8))

    # ---- objects, generated per cell ---------------------------------------------------------------
    @functools.lru_cache(maxsize=4096)
    def rocks_in_cell(self, i: int, j: int) -> tuple[obj.Rock, ...]:
        rng = _cell_rng(self.seed, 1, i, j)
        centre = np.array([(i + 0.5) * _ROCK_CELL_M]), np.array([(j + 0.5) * _ROCK_CELL_M])
        rubble = 1.0 - float(self.sandiness(*centre)[0])
        field = float(smoothstep(-0.3, 0.4, fbm(*centre, self.seed * 7 + 5, wavelength=20.0, octaves=2))[0])
        kind = self._kind
        count = rng.poisson(7.0 * rubble * field + 0.2 if kind.rocks is None else kind.rocks * (0.5 + field))
        x = (i + rng.uniform(size=count)) * _ROCK_CELL_M
        y = (j + rng.uniform(size=count)) * _ROCK_CELL_M
        r0, r1 = kind.rock_radius_m
        rx = r0 + (r1 - r0) * rng.uniform(size=count) ** 2
        ry = rx * rng.uniform(0.5, 1.0, size=count)
        height = np.minimum(rx, ry) * rng.uniform(0.6, 1.2, size=count)
        angle = rng.uniform(0, np.pi, size=count)
        seeds = rng.integers(1 << 30, size=count)
        ground = self.base_height(x, y)
        return tuple(obj.Rock(*map(float, (x[k], y[k], rx[k], ry[k], angle[k], height[k], ground[k])), int(seeds[k]))
                     for k in range(count))

    @functools.lru_cache(maxsize=1024)
    def objects_in_cell(self, i: int, j: int) -> tuple:
        if self._kind.site == "pipeline":
            return self._pipeline_in_cell(i, j)
        if not self._kind.objects:
            return ()
        rng = _cell_rng(self.seed, 2, i, j)
        cx = (i + rng.uniform(0.3, 0.7)) * _OBJECT_CELL_M
        cy = (j + rng.uniform(0.3, 0.7)) * _OBJECT_CELL_M
        kind = rng.choice(["pipe", "chain", "frame", "frame+chain", "none"], p=[0.3, 0.2, 0.25, 0.15, 0.1])
        ground = self._ground
        out = []
        if kind == "pipe":
            half, angle = rng.uniform(4.0, 9.0), rng.uniform(0, np.pi)
            ax, ay = cx - half * np.cos(angle), cy - half * np.sin(angle)
            bx, by = cx + half * np.cos(angle), cy + half * np.sin(angle)
            out.append(obj.Pipe(ax, ay, bx, by, rng.uniform(0.12, 0.3), ground(ax, ay), ground(bx, by)))
        if kind in ("frame", "frame+chain"):
            out.append(obj.Frame(cx, cy, rng.uniform(1.5, 3.5), rng.uniform(1.2, 2.5), rng.uniform(0, np.pi),
                                 rng.uniform(0.1, 0.18), rng.uniform(0.12, 0.3), ground(cx, cy)))
        if kind in ("chain", "frame+chain"):
            length, angle = rng.uniform(5.0, 10.0), rng.uniform(0, np.pi)
            link = rng.uniform(0.14, 0.22)
            s = np.arange(0.0, length, 0.8 * link)
            wiggle = 0.6 * np.sin(2 * np.pi * s / rng.uniform(3.0, 6.0) + rng.uniform(0, 6.3))
            out.append(self._chain(np.array([cx, cy]) - 0.5 * length * _unit(angle), angle, s, wiggle, link))
        return tuple(out)

    def _ground(self, x: float, y: float) -> float:
        """The smooth ground's height at one point (what objects rest on)."""
        return float(self.base_height(np.array(x), np.array(y)))

    def _chain(self, start: np.ndarray, angle: float, s: np.ndarray, wiggle: np.ndarray, link: float) -> obj.Chain:
        """A chain whose links lie at distances ``s`` from ``start`` along ``angle``, offset sideways by
        ``wiggle``, each on the smooth ground."""
        u = _unit(angle)
        centres = start + s[:, None] * u + wiggle[:, None] * np.array([-u[1], u[0]])
        tangent = np.gradient(centres, axis=0)
        return obj.Chain(centres, np.arctan2(tangent[:, 1], tangent[:, 0]),
                         self.base_height(centres[:, 0], centres[:, 1]), link)

    def _pipeline_in_cell(self, i: int, j: int) -> tuple:
        """The pieces of the pipeline (a straight line through the site, along its heading) in object cell
        (i, j): ``_PIPE_PIECE_M`` long, each resting on the smooth ground at both ends, one radius for the line."""
        x0, y0, heading = self.site
        radius = self._pipe_radius
        u = np.array([np.cos(heading), np.sin(heading)])
        lo, hi = np.array([i, j], dtype=float) * _OBJECT_CELL_M, np.array([i + 1, j + 1], dtype=float) * _OBJECT_CELL_M
        # the stretch of the line inside the cell (slab clipping), in whole pieces counted from the site
        t0, t1 = -np.inf, np.inf
        for k in range(2):
            if abs(u[k]) < 1e-12:
                if not lo[k] <= (x0, y0)[k] < hi[k]:
                    return ()
                continue
            a, b = sorted(((lo[k] - (x0, y0)[k]) / u[k], (hi[k] - (x0, y0)[k]) / u[k]))
            t0, t1 = max(t0, a), min(t1, b)
        if t1 <= t0:
            return ()
        ends = _PIPE_PIECE_M * np.arange(np.floor(t0 / _PIPE_PIECE_M), np.ceil(t1 / _PIPE_PIECE_M) + 1)
        ex, ey = x0 + ends * u[0], y0 + ends * u[1]
        z = self.base_height(ex, ey)
        return tuple(obj.Pipe(float(ex[k]), float(ey[k]), float(ex[k + 1]), float(ey[k + 1]), radius,
                              float(z[k]), float(z[k + 1])) for k in range(len(ends) - 1)
                     if (t0 <= ends[k] < t1))

    def _wreck(self, rng: np.random.Generator) -> tuple:
        """A wreck's debris field around the site: a large frame on the heading (the hull's ribs), smaller
        frames strewn about, and two chains."""
        x0, y0, heading = self.site
        ground = self._ground
        out = [obj.Frame(x0, y0, rng.uniform(5.0, 7.0), rng.uniform(2.0, 3.0), heading, 0.25, 0.35, ground(x0, y0))]
        for _ in range(int(rng.integers(4, 7))):
            r, a = _WRECK_RADIUS_M * np.sqrt(rng.uniform(0.05, 1.0)), rng.uniform(0, 2 * np.pi)
            cx, cy = x0 + r * np.cos(a), y0 + r * np.sin(a)
            out.append(obj.Frame(cx, cy, rng.uniform(1.0, 3.0), rng.uniform(0.8, 2.0), rng.uniform(0, np.pi),
                                 rng.uniform(0.1, 0.2), rng.uniform(0.12, 0.3), ground(cx, cy)))
        for _ in range(2):
            a, link = rng.uniform(0, np.pi), rng.uniform(0.14, 0.22)
            s = np.arange(0.0, rng.uniform(5.0, 9.0), 0.8 * link)
            start = np.array([x0, y0]) + rng.uniform(-3.0, 3.0, 2) - 0.5 * s[-1] * _unit(a)
            out.append(self._chain(start, a, s, 0.5 * np.sin(2 * np.pi * s / 4.0), link))
        return tuple(out)

    def _objects_near(self, xmin: float, xmax: float, ymin: float, ymax: float) -> list:
        candidates = list(self._site_objects)
        for size, getter, reach in ((_ROCK_CELL_M, self.rocks_in_cell, 1), (_OBJECT_CELL_M, self.objects_in_cell, 1)):
            for i in range(int(np.floor(xmin / size)) - reach, int(np.floor(xmax / size)) + reach + 1):
                for j in range(int(np.floor(ymin / size)) - reach, int(np.floor(ymax / size)) + reach + 1):
                    candidates.extend(getter(i, j))
        found = []
        for o in candidates:
            bx0, bx1, by0, by1 = o.bbox()
            if bx1 >= xmin and bx0 <= xmax and by1 >= ymin and by0 <= ymax:
                found.append(o)
        return found

    # ---- tiles -------------------------------------------------------------------------------------
    def tile(self, i: int, j: int) -> Tile:
        """The baked tile whose origin is (i, j) * tile_size_m (cached, least recently used evicted)."""
        key = (i, j)
        if key in self._tiles:
            self._tiles.move_to_end(key)
            return self._tiles[key]
        tile = self._bake(i, j)
        self._tiles[key] = tile
        while len(self._tiles) > self._cache_tiles:
            self._tiles.popitem(last=False)
        return tile

    def _bake(self, i: int, j: int) -> Tile:
        n, res = self.samples_per_tile, self.resolution_m
        xs = i * self.tile_size_m + res * np.arange(n)
        ys = j * self.tile_size_m + res * np.arange(n)
        X, Y = np.meshgrid(xs, ys)
        fields = self._smooth_fields(i, j)
        sand = fields["sand"]
        height = fields["base"] + self._ripples(X, Y, sand, fields["warp"])
        material = np.zeros(X.shape, dtype=np.int8)
        for o in self._objects_near(xs[0], xs[-1], ys[0], ys[-1]):
            bx0, bx1, by0, by1 = o.bbox()
            c0, c1 = max(int(np.floor((bx0 - xs[0]) / res)), 0), min(int(np.ceil((bx1 - xs[0]) / res)) + 1, n)
            r0, r1 = max(int(np.floor((by0 - ys[0]) / res)), 0), min(int(np.ceil((by1 - ys[0]) / res)) + 1, n)
            if c0 >= c1 or r0 >= r1:
                continue
            top = o.top(X[r0:r1, c0:c1], Y[r0:r1, c0:c1])
            patch = height[r0:r1, c0:c1]
            above = top > patch  # NaN (object absent) compares False
            patch[above] = top[above]
            material[r0:r1, c0:c1][above] = o.material
        albedo, weights = self._paint(fields, material)
        return Tile(height.astype(np.float32), albedo, weights)

    def _smooth_fields(self, i: int, j: int) -> dict[str, np.ndarray]:
        """The low-frequency fields of a tile (smallest wavelength >= 0.75 m), evaluated on a grid
        _COARSE times coarser and Catmull-Rom upsampled: 16x fewer noise evaluations, sub-mm difference."""
        n, res, f = self.samples_per_tile, self.resolution_m, _COARSE
        step = f * res
        xc = i * self.tile_size_m + step * np.arange(-1, n // f + 2)
        yc = j * self.tile_size_m + step * np.arange(-1, n // f + 2)
        Xc, Yc = np.meshgrid(xc, yc)
        coarse = {
            "sand": self.sandiness(Xc, Yc),
            "base": self.base_height(Xc, Yc),
            "warp": 0.5 * fbm(Xc, Yc, self.seed * 7 + 4, wavelength=6.0, octaves=2),
            "tint": 1.0 + 0.12 * fbm(Xc, Yc, self.seed * 7 + 6, wavelength=3.0, octaves=3),
            "mud": fbm(Xc, Yc, self.seed * 7 + 7, wavelength=9.0, octaves=2),
            "algae": fbm(Xc, Yc, self.seed * 7 + 8, wavelength=4.0, octaves=3),
        }
        fields = {k: catmull_rom_upsample(v, f, n) for k, v in coarse.items()}
        fields["sand"] = np.clip(fields["sand"], 0.0, 1.0)
        kind = self._kind
        fields["mud"] = smoothstep(0.1, 0.6, fields["mud"]) if kind.mud is None else np.full_like(fields["mud"], kind.mud)
        if kind.algae is None:
            fields["algae"] = smoothstep(0.15, 0.55, fields["algae"]) * (1.0 - fields["sand"])
        else:  # a meadow: the cover, with bare patches where the drawn field is lowest
            fields["algae"] = kind.algae * smoothstep(-0.8, -0.5, fields["algae"]) * (1.0 - fields["sand"])
        return fields

    def _paint(self, fields: dict[str, np.ndarray], material: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sand, tint, mud, algae = fields["sand"], fields["tint"], fields["mud"], fields["algae"]
        albedo = np.empty(sand.shape + (3,))
        ground = np.array(_MATERIAL_ALBEDO[obj.SAND])
        rubble = np.array(_MATERIAL_ALBEDO[obj.ROCK]) * 1.2
        base = sand[..., None] * ground + (1.0 - sand[..., None]) * rubble
        base = base * (1.0 - 0.45 * mud[..., None])
        weed = np.array([0.16, 0.30, 0.12])
        cover = self._kind.weed_cover * algae[..., None]
        albedo[:] = base * (1.0 - cover) + cover * weed
        weights = np.zeros(sand.shape + (len(DETAIL_LAYERS),))
        weights[..., 0] = self._kind.gravel_detail * (1.0 - sand)
        weights[..., 1] = 0.9 * algae
        for m, colour in _MATERIAL_ALBEDO.items():
            if m == obj.SAND:
                continue
            where = material == m
            if not np.any(where):
                continue
            albedo[where] = colour
            if m == obj.ROCK:
                weights[where] = (0.9, 0.4 * float(algae[where].mean()), 0.0)
            else:
                weights[where] = _MATERIAL_DETAIL[m]
        albedo *= tint[..., None]
        to_u8 = lambda a: np.clip(a * 255.0 + 0.5, 0, 255).astype(np.uint8)  # noqa: E731
        return to_u8(albedo), to_u8(weights)

    # ---- windows and point queries -----------------------------------------------------------------
    def window(self, xmin: float, xmax: float, ymin: float, ymax: float) -> GroundWindow:
        """Grids covering the rectangle (plus one sample for interpolation), reused while they still cover."""
        s = self.tile_size_m
        i0, i1 = int(np.floor(xmin / s)), int(np.floor((xmax + 2 * self.resolution_m) / s))
        j0, j1 = int(np.floor(ymin / s)), int(np.floor((ymax + 2 * self.resolution_m) / s))
        if self._window is not None and self._window.contains(xmin, xmax, ymin, ymax):
            return self._window
        rows = [[self.tile(i, j) for i in range(i0, i1 + 1)] for j in range(j0, j1 + 1)]
        height = np.block([[t.height for t in row] for row in rows])
        albedo = np.concatenate([np.concatenate([t.albedo for t in row], axis=1) for row in rows], axis=0)
        weights = np.concatenate([np.concatenate([t.weights for t in row], axis=1) for row in rows], axis=0)
        self._window = GroundWindow(i0 * s, j0 * s, self.resolution_m, height, albedo, weights,
                                    float(height.min()), float(height.max()))
        return self._window

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height (world z, metres) at world points, the same bilinear surface the renderer sees."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        out = np.empty(np.broadcast(x, y).shape)
        x, y = np.broadcast_to(x, out.shape), np.broadcast_to(y, out.shape)
        res, n = self.resolution_m, self.samples_per_tile
        gx, gy = x / res, y / res
        cx, cy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
        fx, fy = gx - cx, gy - cy

        def sample(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
            ti, tj = np.floor_divide(ix, n), np.floor_divide(iy, n)
            vals = np.empty(ix.shape)
            for key in set(zip(ti.ravel().tolist(), tj.ravel().tolist())):
                sel = (ti == key[0]) & (tj == key[1])
                vals[sel] = self.tile(*key).height[iy[sel] - key[1] * n, ix[sel] - key[0] * n]
            return vals

        a, b = sample(cx, cy), sample(cx + 1, cy)
        c, d = sample(cx, cy + 1), sample(cx + 1, cy + 1)
        top = a + (b - a) * fx
        out[...] = top + (c + (d - c) * fx - top) * fy
        return out


def sample_pair_poses(*args, **kwargs):
    """Two camera poses over ``scene`` that see common ground; see ``marvo.sim.pairs.sample_pair_poses``."""
    from marvo.sim.pairs import sample_pair_poses as impl

    return impl(*args, **kwargs)
