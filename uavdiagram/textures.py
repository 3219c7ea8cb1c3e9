"""Deterministic, high-contrast textures for the arena and office surfaces (paper Sec. VII).

The real arena was black and had to be dressed with "a textured carpet, a desk, several
boxes and other objects" so that the onboard dense RGB-D odometry had something to
track. Photometric alignment needs strong grey-level gradients at every pyramid level,
so each texture is a sum of smoothed-noise octaves plus random shapes with feature sizes
from ~2 cm to ~50 cm *in world units* on its surface, histogram-equalised, then tinted
with a per-surface colour pair (luminance stays monotonic in the equalised grey level).

Drake maps the whole image once onto every face of a box, so each `Surface` gives the
physical size of the face it is meant for; the image has that aspect ratio, which keeps
texels square (no stretching).
"""

import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# Bump when the generator changes, so stale caches are not reused.
GENERATOR_VERSION = 1
# Feature scales of the noise octaves and of the shape bands [m].
OCTAVES_M = (0.02, 0.045, 0.1, 0.22, 0.5)
# Fraction of the image each shape band covers, and a cap on shapes per band.
SHAPE_COVERAGE = 0.35
MAX_SHAPES_PER_OCTAVE = 800


@dataclass(frozen=True)
class Surface:
    """A texture for one kind of face: physical face size and colour pair."""

    width_m: float  # physical width of the face (image columns) [m]
    height_m: float  # physical height of the face (image rows) [m]
    max_px: int  # image size along the longer side [px]
    dark_rgb: tuple[int, int, int]  # colour of grey level 0 (0-255)
    light_rgb: tuple[int, int, int]  # colour of grey level 255 (0-255)


# Names are the file stems the world SDFs under scenarios/models/ use.
SURFACES: dict[str, Surface] = {
    "floor_carpet": Surface(10.0, 10.0, 1024, (25, 20, 45), (235, 200, 150)),
    "wall_north": Surface(10.4, 3.0, 1024, (20, 35, 30), (210, 235, 220)),
    "wall_south": Surface(10.4, 3.0, 1024, (40, 25, 20), (240, 220, 190)),
    "wall_west": Surface(10.4, 3.0, 1024, (20, 25, 45), (200, 215, 245)),
    "wall_east": Surface(10.4, 3.0, 1024, (35, 35, 20), (235, 235, 200)),
    "ceiling": Surface(10.4, 10.4, 1024, (30, 30, 30), (235, 235, 235)),
    "obstacle": Surface(0.5, 3.0, 1024, (60, 10, 10), (250, 210, 120)),
    "desk_top": Surface(1.6, 0.8, 512, (45, 25, 10), (240, 200, 150)),
    "desk_leg": Surface(0.05, 0.71, 256, (15, 15, 15), (200, 200, 200)),
    "cabinet": Surface(1.2, 1.8, 512, (10, 30, 50), (200, 230, 250)),
    "box_a": Surface(0.6, 0.6, 512, (50, 30, 10), (250, 220, 160)),
    "box_b": Surface(0.4, 0.4, 512, (10, 40, 10), (190, 250, 170)),
    "box_c": Surface(0.5, 0.5, 512, (40, 10, 40), (250, 190, 240)),
    "box_d": Surface(0.45, 0.45, 512, (10, 30, 40), (170, 240, 250)),
    "box_e": Surface(0.7, 0.7, 512, (45, 40, 10), (250, 245, 150)),
    # scenarios/models/office.sdf (it also uses desk_top, desk_leg and cabinet)
    "office_floor": Surface(8.0, 6.0, 1024, (35, 25, 20), (225, 215, 190)),
    "office_wall_north": Surface(6.4, 2.8, 1024, (25, 35, 45), (215, 230, 240)),
    "office_wall_south": Surface(6.4, 2.8, 1024, (45, 30, 30), (245, 225, 215)),
    "office_wall_west": Surface(8.4, 2.8, 1024, (30, 40, 25), (225, 240, 205)),
    "office_wall_east": Surface(8.4, 2.8, 1024, (40, 30, 45), (235, 220, 245)),
    "office_ceiling": Surface(8.4, 6.4, 1024, (35, 35, 40), (240, 240, 230)),
    "desk_top_b": Surface(1.6, 0.8, 512, (20, 30, 20), (210, 240, 200)),
    "desk_top_c": Surface(1.6, 0.8, 512, (40, 20, 30), (250, 200, 220)),
    "desk_top_d": Surface(1.6, 0.8, 512, (20, 25, 40), (200, 215, 250)),
    "chair_seat": Surface(0.45, 0.45, 512, (10, 20, 50), (150, 200, 255)),
    "chair_back": Surface(0.45, 0.5, 512, (15, 15, 45), (170, 190, 250)),
    "chair_post": Surface(0.05, 0.425, 256, (20, 20, 20), (210, 210, 210)),
    "shelf_a": Surface(1.1, 1.9, 512, (50, 25, 5), (250, 215, 140)),
    "shelf_b": Surface(1.1, 1.9, 512, (5, 35, 35), (160, 245, 235)),
    "shelf_c": Surface(1.1, 1.9, 512, (45, 10, 20), (250, 180, 190)),
    # scenarios/models/hall.sdf (it also uses the office's floor, walls, ceiling, cabinet, box_e)
    "hall_partition_west": Surface(2.2, 2.8, 1024, (20, 40, 35), (230, 245, 215)),
    "hall_partition_east": Surface(2.2, 2.8, 1024, (45, 25, 35), (245, 215, 225)),
}


def cache_dir(seed: int) -> Path:
    """Directory of the textures for `seed`: $UAVDIAGRAM_CACHE or ~/.cache/uavdiagram."""
    root = Path(os.environ.get("UAVDIAGRAM_CACHE", Path.home() / ".cache" / "uavdiagram"))
    return root / "textures" / f"v{GENERATOR_VERSION}" / f"seed_{seed}"


def _image_shape(surface: Surface) -> tuple[int, int]:
    scale = surface.max_px / max(surface.width_m, surface.height_m)
    return max(8, round(surface.height_m * scale)), max(8, round(surface.width_m * scale))


def make_texture(name: str, seed: int) -> np.ndarray:
    """The RGB uint8 texture of surface `name` for `seed` (pure function of both)."""
    surface = SURFACES[name]
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    rows, cols = _image_shape(surface)
    px_per_m = cols / surface.width_m
    grey = np.zeros((rows, cols), np.float32)
    for scale_m in OCTAVES_M:
        cell = max(scale_m * px_per_m, 1.0)
        coarse = rng.standard_normal((int(rows / cell) + 2, int(cols / cell) + 2))
        layer = cv2.resize(coarse.astype(np.float32), (cols, rows), interpolation=cv2.INTER_CUBIC)
        grey += layer / max(float(layer.std()), 1e-6)
    # Sharp-edged shapes, one band per octave (sizes up to half the face), each band
    # covering about a third of the image.
    shapes = np.zeros_like(grey)
    largest_px = 0.5 * min(rows, cols)
    for scale_m in OCTAVES_M:
        size_px = min(scale_m * px_per_m, largest_px)
        count = min(int(SHAPE_COVERAGE * rows * cols / size_px**2), MAX_SHAPES_PER_OCTAVE)
        sizes = size_px * rng.uniform(0.6, 1.5, count)
        centres = np.column_stack([rng.integers(cols, size=count), rng.integers(rows, size=count)])
        values = rng.uniform(-3.0, 3.0, count)
        aspects = rng.uniform(0.3, 1.0, count)
        angles = rng.uniform(0.0, 180.0, count)
        is_disc = rng.random(count) < 0.5
        for size, (cx, cy), value, aspect, angle, disc in zip(
            sizes, centres.tolist(), values, aspects, angles, is_disc
        ):
            if disc:
                cv2.circle(shapes, (cx, cy), max(int(size / 2), 1), float(value), -1, cv2.LINE_AA)
            else:
                corners = cv2.boxPoints(((cx, cy), (size, aspect * size), angle))
                cv2.fillConvexPoly(shapes, corners.astype(np.int32), float(value), cv2.LINE_AA)
    grey += shapes
    grey = cv2.normalize(grey, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    g = cv2.equalizeHist(grey).astype(np.float32)[..., None] / 255.0
    dark = np.array(surface.dark_rgb, np.float32)
    light = np.array(surface.light_rgb, np.float32)
    return np.round(dark + g * (light - dark)).astype(np.uint8)


def ensure_textures(seed: int) -> Path:
    """Write every missing texture PNG for `seed` and return their directory."""
    directory = cache_dir(seed)
    directory.mkdir(parents=True, exist_ok=True)
    for name in SURFACES:
        path = directory / f"{name}.png"
        if path.exists():
            continue
        # Write then rename, so a concurrent reader never sees a partial file.
        tmp = directory / f".{name}.{os.getpid()}.png"
        bgr = cv2.cvtColor(make_texture(name, seed), cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(tmp), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        os.replace(tmp, path)
    return directory
