"""SLAM-like noise drawn into a clean occupancy grid: the defects of maps made on real cars, for the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from scipy import ndimage
from skimage import draw

FREE, UNKNOWN, OCCUPIED = 254, 205, 0
"""Grey levels of a trinary map_server image."""


def slam_image(free: np.ndarray, rng: np.random.Generator, resolution: float = 0.05, beyond: str = "unknown",
               specks: int = 30, spurs: int = 6, stray_lines: int = 4, gaps: int = 4, gap_cells: int = 5,
               unknown_patches: int = 10) -> np.ndarray:
    """Grey levels (H, W) of the grid `free` (row 0 on top, cells of `resolution` m) with one-cell walls and noise.

    Walls become one cell thin; what lies behind them is unknown, or free (`beyond="free"`, as on the race-track
    database maps). Then: `gaps` openings `gap_cells` wide in the walls, `specks` single cells or pairs of wall
    in the free space, `spurs` one-cell lines of 0.2-0.6 m sticking out of a wall into the free space,
    `stray_lines` one-cell lines of 0.3-0.8 m floating in it, and `unknown_patches` blobs of two to six unknown cells.
    """
    wall = ndimage.binary_dilation(free, structure=np.ones((3, 3))) & ~free
    image = np.full(free.shape, FREE if beyond == "free" else UNKNOWN, np.uint8)
    image[free], image[wall] = FREE, OCCUPIED
    to_wall = ndimage.distance_transform_edt(free)
    # Free cells at least three cells from any wall, and free cells touching a wall.
    inner, edge = np.argwhere(to_wall > 3), np.argwhere(free & (to_wall < 1.5))
    pick = lambda cells, count: cells[rng.choice(len(cells), count, replace=False)]  # noqa: E731
    half = gap_cells // 2
    # Gaps at least 2 m apart: two close together make one opening wider than each.
    apart: list[np.ndarray] = []
    for cell in edge[rng.permutation(len(edge))]:
        if len(apart) < gaps and all(np.hypot(*(cell - other)) * resolution > 2.0 for other in apart):
            apart.append(cell)
    for row, col in apart:
        window = image[max(row - half, 0): row + half + 1, max(col - half, 0): col + half + 1]
        window[window == OCCUPIED] = FREE
    for row, col in pick(inner, specks):
        image[row, col: col + rng.integers(1, 3)] = OCCUPIED
    into_track = np.gradient(to_wall)
    for row, col in pick(edge, spurs):
        angle = np.arctan2(into_track[0][row, col], into_track[1][row, col]) + rng.uniform(-0.7, 0.7)
        _line(image, free, row, col, rng.uniform(0.2, 0.6) / resolution, angle)
    for row, col in pick(inner, stray_lines):
        _line(image, free, row, col, rng.uniform(0.3, 0.8) / resolution, rng.uniform(0, 2 * np.pi))
    for row, col in pick(inner, unknown_patches):
        image[row: row + rng.integers(1, 3), col: col + rng.integers(2, 4)] = UNKNOWN
    return image


def _line(image: np.ndarray, free: np.ndarray, row: int, col: int, length: float, angle: float) -> None:
    """A one-cell line of wall from (row, col) at `angle` (index space), drawn over the clean grid's free cells only."""
    rows, cols = draw.line(row, col, int(round(row + length * np.sin(angle))), int(round(col + length * np.cos(angle))))
    keep = (rows >= 0) & (rows < image.shape[0]) & (cols >= 0) & (cols < image.shape[1])
    keep[keep] = free[rows[keep], cols[keep]]
    image[rows[keep], cols[keep]] = OCCUPIED


def write_map(yaml_path: Path, image: np.ndarray, resolution: float, origin, **keys) -> Path:
    """Writes a grey image as PGM and its YAML (map_server keys; `keys` add or replace some, None drops one)."""
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image_path = yaml_path.with_suffix(".pgm")
    Image.fromarray(image).save(image_path)
    meta = {"image": image_path.name, "resolution": resolution, "origin": [float(v) for v in origin],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, **keys}
    yaml_path.write_text(yaml.safe_dump({k: v for k, v in meta.items() if v is not None}, sort_keys=False))
    return yaml_path
