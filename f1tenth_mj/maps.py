"""F1TENTH occupancy-grid maps: a YAML file (ROS map_server format) and its PGM or PNG image."""

from __future__ import annotations

import dataclasses
import functools
import logging
from pathlib import Path

import numpy as np
import yaml
from PIL import Image


class MapError(ValueError):
    """A map file that cannot be used, with the file and the problem in its message."""


@dataclasses.dataclass(frozen=True)
class MapSpec:
    """An occupancy grid and its placement in the world (ROS map_server convention)."""

    yaml_path: Path
    """The map's YAML file."""
    image_path: Path
    """The map's image, resolved relative to the YAML file."""
    resolution: float
    """Side of one cell (m)."""
    origin: tuple[float, float, float]
    """World pose (x, y, yaw) of the lower-left corner of the image."""
    negate: bool
    """Whether white means occupied."""
    occupied_thresh: float
    """Occupancy probability above which a cell is occupied."""
    free_thresh: float
    """Occupancy probability below which a cell is free."""
    image: np.ndarray = dataclasses.field(repr=False)
    """Grey levels (H, W) in [0, 255], row 0 at the top of the image."""
    defaulted: tuple[str, ...] = ()
    """Keys the YAML left out, set to the ROS map_server defaults (MAP_SERVER_DEFAULTS)."""

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the grid."""
        return self.image.shape

    @property
    def occupancy(self) -> np.ndarray:
        """Occupancy probability per cell (map_server: p = (255 - grey) / 255, or grey / 255 if negate)."""
        return self._occupancy_of_grey[self.image]

    @property
    def _occupancy_of_grey(self) -> np.ndarray:
        """Occupancy probability (256,) of each grey level: a lookup is faster than arithmetic on a large image."""
        grey = np.arange(256) / 255.0
        return grey if self.negate else 1.0 - grey

    @functools.cached_property
    def free(self) -> np.ndarray:
        """True where the cell is free (drivable); unknown cells are not free. Read-only, computed once."""
        return _read_only((self._occupancy_of_grey < self.free_thresh)[self.image])

    @functools.cached_property
    def occupied(self) -> np.ndarray:
        """True where the cell is occupied. Read-only, computed once."""
        return _read_only((self._occupancy_of_grey > self.occupied_thresh)[self.image])

    def pixel_to_world(self, rows, cols) -> np.ndarray:
        """World (x, y) of cell centres; row 0 is the top of the image (largest y)."""
        rows, cols = np.asarray(rows, dtype=np.float64), np.asarray(cols, dtype=np.float64)
        u = (cols + 0.5) * self.resolution
        v = (self.shape[0] - rows - 0.5) * self.resolution
        x0, y0, yaw = self.origin
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([x0 + c * u - s * v, y0 + s * u + c * v], axis=-1)

    def world_to_pixel(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of the cells that contain world points (N, 2) or (2,); may lie outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        x0, y0, yaw = self.origin
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = xy[..., 0] - x0, xy[..., 1] - y0
        u, v = c * dx + s * dy, -s * dx + c * dy
        cols = np.floor(u / self.resolution).astype(np.int64)
        rows = self.shape[0] - 1 - np.floor(v / self.resolution).astype(np.int64)
        return rows, cols

    def edited(self, make_free: np.ndarray, make_occupied: np.ndarray) -> MapSpec:
        """A copy whose cells in the masks (H, W) are free and occupied (grid cleaning); the files stay as they are."""
        image = self.image.copy()
        free_grey, occupied_grey = (0, 255) if self.negate else (255, 0)
        image[make_free] = free_grey
        image[make_occupied] = occupied_grey
        return dataclasses.replace(self, image=image)

    def is_free(self, xy) -> np.ndarray:
        """True for world points that fall in free cells; points off the grid are not free."""
        rows, cols = self.world_to_pixel(xy)
        inside = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        result = np.zeros(rows.shape, dtype=bool)
        result[inside] = self.free[rows[inside], cols[inside]]
        return result


def _read_only(array: np.ndarray) -> np.ndarray:
    """The array, flagged read-only (it is cached on a frozen map and shared by its users)."""
    array.setflags(write=False)
    return array


_KEYS = {
    "image": str,
    "resolution": (int, float),
    "origin": list,
    "negate": (int, bool),
    "occupied_thresh": (int, float),
    "free_thresh": (int, float),
}
MAP_SERVER_DEFAULTS = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
"""What the ROS map_server assumes for the keys many published maps leave out."""

_log = logging.getLogger(__name__)
# Each map's note about assumed keys is said once per process, not once per load.
_noted: set[Path] = set()


def load_map(yaml_path) -> MapSpec:
    """Reads a map YAML and its image; raises MapError naming the file and the problem."""
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise MapError(f"{yaml_path}: map file not found")
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise MapError(f"{yaml_path}: not valid YAML ({error})") from None
    if not isinstance(meta, dict):
        raise MapError(f"{yaml_path}: expected a mapping of map keys, got {type(meta).__name__}")
    defaulted = tuple(key for key in MAP_SERVER_DEFAULTS if key not in meta)
    meta = {**{key: MAP_SERVER_DEFAULTS[key] for key in defaulted}, **meta}
    for key, kind in _KEYS.items():
        if key not in meta:
            raise MapError(f"{yaml_path}: missing key '{key}'")
        if not isinstance(meta[key], kind) or (kind == (int, float) and isinstance(meta[key], bool)):
            raise MapError(f"{yaml_path}: key '{key}' has the wrong type ({meta[key]!r})")
    origin = meta["origin"]
    if len(origin) != 3 or not all(isinstance(v, (int, float)) for v in origin):
        raise MapError(f"{yaml_path}: 'origin' must be [x, y, yaw], got {origin!r}")
    if meta["resolution"] <= 0:
        raise MapError(f"{yaml_path}: 'resolution' must be positive, got {meta['resolution']!r}")
    if not 0 <= meta["free_thresh"] < meta["occupied_thresh"] <= 1:
        raise MapError(
            f"{yaml_path}: need 0 <= free_thresh < occupied_thresh <= 1, "
            f"got {meta['free_thresh']!r} and {meta['occupied_thresh']!r}"
        )
    image_path = (yaml_path.parent / meta["image"]).resolve()
    if not image_path.is_file():
        raise MapError(f"{yaml_path}: image '{meta['image']}' not found at {image_path}")
    try:
        with Image.open(image_path) as img:
            image = np.asarray(img.convert("L"), dtype=np.uint8)
    except Exception as error:  # Pillow raises many kinds for a bad image.
        raise MapError(f"{yaml_path}: image {image_path} cannot be read ({error})") from None
    if image.ndim != 2 or min(image.shape) < 8:
        raise MapError(f"{yaml_path}: image {image_path} is too small ({image.shape})")
    if defaulted and yaml_path.resolve() not in _noted:
        _noted.add(yaml_path.resolve())
        _log.warning("%s: no %s in the YAML; using the ROS map_server defaults (%s)", yaml_path, ", ".join(defaulted),
                     ", ".join(f"{key} {MAP_SERVER_DEFAULTS[key]}" for key in defaulted))
    return MapSpec(
        yaml_path=yaml_path.resolve(),
        image_path=image_path,
        resolution=float(meta["resolution"]),
        origin=tuple(float(v) for v in origin),
        negate=bool(meta["negate"]),
        occupied_thresh=float(meta["occupied_thresh"]),
        free_thresh=float(meta["free_thresh"]),
        image=image,
        defaulted=defaulted,
    )


def save_map(yaml_path, free: np.ndarray, resolution: float, origin=(0.0, 0.0, 0.0)) -> MapSpec:
    """Writes a boolean free-space grid (row 0 at the top) as PNG + YAML (free white, occupied black)."""
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image_path = yaml_path.with_suffix(".png")
    Image.fromarray(np.where(free, 255, 0).astype(np.uint8)).save(image_path)
    meta = {"image": image_path.name, "resolution": float(resolution), "origin": [float(v) for v in origin],
            **MAP_SERVER_DEFAULTS}
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return load_map(yaml_path)
