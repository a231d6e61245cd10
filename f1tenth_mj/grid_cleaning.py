"""The drivable ring of an occupancy grid, found after cleaning the grid of the noise of SLAM maps.

Maps made by SLAM on real cars carry specks and stray scan lines inside the free space, gaps in walls the
laser saw through, and walls one cell thin. Before the ring is chosen, openings in walls narrower than
`max_gap` that join two free regions are closed; then the pieces of wall that separate nothing (free space of
one region all round them) are removed when they are small (specks) or thin and short (stray scan lines, in
the free space or sticking out of a wall). The track is the largest free region that encloses a hole (the
infield).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage
from skimage import morphology

from f1tenth_mj.maps import MapError, MapSpec

FREE_CONNECTIVITY = ndimage.generate_binary_structure(2, 1)
"""Free cells connect through edges only, so a one-cell diagonal wall still separates two regions."""
WALL_CONNECTIVITY = ndimage.generate_binary_structure(2, 2)
"""Walls connect through corners as well (the dual connectivity)."""
# Islands of wall shorter than this (m) that separate nothing are noise to the search for gaps (a wall broken
# into such pieces has openings wider than the gaps closed anyway).
_SHORT_WALL = 1.0
# A ring's hole must hold at least this share of the ring's own area, or span this share of its extent
# (smaller holes are specks of noise).
_MIN_HOLE_SHARE = 0.01
_MIN_HOLE_SPAN = 0.25


@dataclasses.dataclass(frozen=True)
class CleaningLimits:
    """How much noise cleaning removes from a grid; lengths in metres."""

    max_gap: float = 0.3
    """Widest opening in a wall that is closed (narrower than the car, so never a way through)."""
    max_speck_area: float = 0.02
    """Pieces of wall or unknown smaller than this (m^2, a 0.14 m square) that separate nothing: specks, removed."""
    max_line_width: float = 0.1
    """Wall this thin that separates nothing is a stray scan line, removed up to max_line_length."""
    max_line_length: float = 3.0
    """Longest stray line removed; a thin wall longer than this stays even where nothing lies behind it."""

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{field.name} must be a non-negative number of metres, got {value!r}")


@dataclasses.dataclass(frozen=True)
class Cleaning:
    """What cleaning changed in a grid before its ring was chosen."""

    limits: CleaningLimits
    gaps_closed: int
    """Openings in walls closed (free passages narrower than max_gap between two free regions)."""
    specks_removed: int
    """Small pieces of wall or unknown that separated nothing (in the free space, or bumps on a wall), now free."""
    stray_lines_removed: int
    """Thin, short pieces of wall that separated nothing (floating, or sticking out of a wall), now free."""
    cells_closed: int
    """Free cells turned to wall."""
    cells_freed: int
    """Wall or unknown cells turned free."""

    def summary(self) -> dict:
        """The counts and limits as a JSON-ready dict."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Ring:
    """The drivable ring of a map: masks (H, W) over the cleaned grid."""

    map: MapSpec
    """The map as cleaned (its free and occupied cells are those the ring was found in)."""
    ring: np.ndarray
    """Free cells of the track."""
    outer: np.ndarray
    """Everything outside the ring's outer wall, the wall included."""
    hole: np.ndarray
    """The infield the ring goes around, its wall included."""
    cleaning: Cleaning | None
    """What was cleaned; None when the grid was taken as it is."""


def drivable_ring(spec: MapSpec, limits: CleaningLimits | None = CleaningLimits()) -> Ring:
    """The ring of free cells that forms the track, after cleaning the grid (limits None: as it is).

    Raises MapError naming the map, where its largest free region lies and what was cleaned, when no ring remains.
    """
    if limits is None:
        return Ring(spec, *_ring(spec, spec.free, None), None)
    free = spec.free
    gap_radius, line_radius = _cells(limits.max_gap / 2, spec), _cells(limits.max_line_width / 2, spec)
    # Beyond the walls' bounding box all is free: nothing to clean there (the race-track database maps).
    window = _around(~free, 2 * max(gap_radius, line_radius) + 4)
    gaps, specks, lines = (np.zeros_like(free) for _ in range(3))
    gaps[window], gap_count = _gaps(free[window], gap_radius, _cells(_SHORT_WALL, spec))
    free = free & ~gaps
    specks[window], lines[window], speck_count, line_count = _noise(free[window], spec, limits)
    free = free | specks | lines
    cleaned = spec.edited(make_free=specks | lines, make_occupied=gaps)
    cleaning = Cleaning(limits, gap_count, speck_count, line_count, int(gaps.sum()), int((specks | lines).sum()))
    note = (f" (after closing {gap_count} gaps in walls up to {limits.max_gap} m and removing {speck_count} specks "
            f"and {line_count} stray lines)")
    return Ring(cleaned, *_ring(cleaned, free, note), cleaning)


def _around(mask: np.ndarray, margin: int) -> tuple[slice, slice]:
    """The bounding box of a mask's cells, `margin` cells wider on each side within the grid (all of it if empty)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return slice(None), slice(None)
    return (slice(max(rows[0] - margin, 0), rows[-1] + margin + 1),
            slice(max(cols[0] - margin, 0), cols[-1] + margin + 1))


def _cells(length: float, spec: MapSpec) -> int:
    """A length (m) in whole cells of the map."""
    return int(round(length / spec.resolution))


def _gaps(free: np.ndarray, radius: int, short_cells: int) -> tuple[np.ndarray, int]:
    """Free cells (H, W) that cut the openings narrower than 2 radius + 1 cells between free regions, and their count.

    The cores of the free regions (the free cells more than radius cells from any wall, once the pieces of wall
    shorter than short_cells that separate nothing are filled in, so that noise does not split a region) each
    claim the free cells nearest them; where two claims meet is a cut, one cell wide. Only the cuts with cells
    on two sides that still reach their own cores stay: the seam across a gap in a wall does, one inside a
    pocket does not.
    """
    none = np.zeros_like(free)
    if radius < 1:
        return none, 0
    regions, _ = ndimage.label(free, structure=FREE_CONNECTIVITY)
    walls, count = ndimage.label(~free, structure=WALL_CONNECTIVITY)
    lone = _lone(walls, count, regions) & (_extents(walls) < short_cells)
    cores, count_cores = ndimage.label(ndimage.binary_erosion(free | lone[walls], structure=morphology.disk(radius)),
                                       structure=FREE_CONNECTIVITY)
    if count_cores < 2:
        return none, 0
    nearest = ndimage.distance_transform_edt(cores == 0, return_distances=False, return_indices=True)
    owner = np.where(free, cores[nearest[0], nearest[1]], 0)
    cut = none.copy()
    for a, b in _NEIGHBOURS:
        cut[a] |= (owner[b] > 0) & (owner[a] > owner[b])
    pieces, count = ndimage.label(cut, structure=WALL_CONNECTIVITY)
    regions, _ = ndimage.label(free & ~cut, structure=FREE_CONNECTIVITY)
    # A cell beside a cut counts for its owner only if it still reaches that owner's core.
    core_region = np.zeros(count_cores + 1, regions.dtype)
    core_region[cores[cores > 0]] = regions[cores > 0]
    claimed = np.where(core_region[owner] == regions, owner, 0)
    apart = np.flatnonzero(_regions_touched(pieces, count, claimed) >= 2)
    return np.isin(pieces, apart), len(apart)


def _regions_touched(pieces: np.ndarray, count: int, regions: np.ndarray) -> np.ndarray:
    """How many labelled regions (H, W) each of `count` labelled pieces (H, W) touches through an edge; (count + 1,)."""
    pairs = [np.stack([pieces[a][touch], regions[b][touch]], axis=1)
             for a, b in _NEIGHBOURS for touch in [(pieces[a] > 0) & (regions[b] > 0)]]
    pairs = np.unique(np.concatenate(pairs), axis=0)
    return np.bincount(pairs[:, 0], minlength=count + 1)


# Slices of a grid and of its neighbours one cell down, up, right and left.
_NEIGHBOURS = [
    ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
    ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
    ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
    ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
]


def _noise(free: np.ndarray, spec: MapSpec, limits: CleaningLimits):
    """(specks, lines, speck count, line count): non-free pieces separating nothing, small or thin and short."""
    blocked = ~free
    regions, _ = ndimage.label(free, structure=FREE_CONNECTIVITY)
    max_cells = limits.max_speck_area / spec.resolution**2
    walls, count = ndimage.label(blocked, structure=WALL_CONNECTIVITY)
    islands = _lone(walls, count, regions) & (np.bincount(walls.ravel(), minlength=count + 1) < max_cells)
    thin = _thin(blocked, regions, _cells(limits.max_line_width / 2, spec))
    pieces, count = ndimage.label(thin & ~islands[walls], structure=WALL_CONNECTIVITY)
    loose = _lone(pieces, count, regions) & (_extents(pieces) <= limits.max_line_length / spec.resolution)
    bumps = loose & (np.bincount(pieces.ravel(), minlength=count + 1) < max_cells)
    lines = loose & ~bumps
    return (islands[walls] | bumps[pieces], lines[pieces], int(islands.sum() + bumps.sum()), int(lines.sum()))


def _thin(blocked: np.ndarray, regions: np.ndarray, radius: int) -> np.ndarray:
    """Non-free cells (H, W) thinner than 2 radius + 1 cells as seen from a free region beside them.

    Seen from one region, every other region counts as wall: a one-cell wall between two regions is thick from
    both sides, a line sticking out of it into one region is thin.
    """
    thin = np.zeros_like(blocked)
    if radius < 1:
        return thin
    disk = morphology.disk(radius)
    boxes = ndimage.find_objects(regions)
    sizes = np.bincount(regions.ravel())
    for label, box in enumerate(boxes, start=1):
        if box is None or sizes[label] < disk.size:
            continue  # no disk of free space fits: nothing in it can be told thin
        window = tuple(slice(max(b.start - radius - 1, 0), b.stop + radius + 1) for b in box)
        # Off the grid counts as wall too: a wall along the image border is not thin.
        other = np.pad(regions[window] != label, radius, constant_values=True)
        thick = ndimage.binary_opening(other, structure=disk)[radius:-radius, radius:-radius]
        thin[window] |= blocked[window] & ~thick
    return thin


def _extents(pieces: np.ndarray) -> np.ndarray:
    """The longer side (cells) of each labelled piece's bounding box; (count + 1,), 0 for the background."""
    return np.array([0] + [max(r.stop - r.start, c.stop - c.start) for r, c in ndimage.find_objects(pieces)])


def _lone(pieces: np.ndarray, count: int, regions: np.ndarray) -> np.ndarray:
    """Which of `count` labelled pieces (H, W) touch exactly one free region and not the image border; (count + 1,)."""
    lone = _regions_touched(pieces, count, regions) == 1
    lone[np.unique(np.concatenate([pieces[0], pieces[-1], pieces[:, 0], pieces[:, -1]]))] = False
    return lone


def _ring(spec: MapSpec, free: np.ndarray, note: str | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ring, outer, hole) masks: the largest free region with a hole, what lies outside it, its hole.

    Regions that touch the image border are taken only when no enclosed one qualifies: on the race-track
    database maps the free space outside the outer wall has a hole too (the whole track).
    """
    note = note or ""
    labels, count = ndimage.label(free, structure=FREE_CONNECTIVITY)
    if count == 0:
        raise MapError(f"{spec.yaml_path}: no closed track found (the map has no free cells{note})")
    sizes = np.bincount(labels.ravel())[1:]
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    touches = np.isin(np.arange(1, count + 1), border)
    boxes = ndimage.find_objects(labels)
    for label in sorted(range(1, count + 1), key=lambda k: (touches[k - 1], -sizes[k - 1])):
        rows, cols = boxes[label - 1]
        window = (slice(max(rows.start - 1, 0), rows.stop + 1), slice(max(cols.start - 1, 0), cols.stop + 1))
        region = labels[window] == label
        # Padding joins everything outside the region's box into one piece of wall: the outside.
        walls, _ = ndimage.label(np.pad(~region, 1, constant_values=True), structure=WALL_CONNECTIVITY)
        outside = walls[0, 0]
        walls = walls[1:-1, 1:-1]
        hole_sizes = np.bincount(walls.ravel(), minlength=outside + 1)
        hole_sizes[[0, outside]] = 0
        hole = int(np.argmax(hole_sizes))
        hole_rows, hole_cols = np.nonzero(walls == hole)
        hole_extent = max(np.ptp(hole_rows), np.ptp(hole_cols)) + 1 if hole else 0
        # An infield drawn as one thin line holds little area but spans much of the ring.
        if hole_sizes[hole] >= 4 and (hole_sizes[hole] >= _MIN_HOLE_SHARE * sizes[label - 1]
                                      or hole_extent >= _MIN_HOLE_SPAN * max(region.shape)):
            ring, outer, inner = (np.full(spec.shape, fill) for fill in (False, True, False))
            ring[window], outer[window], inner[window] = region, walls == outside, walls == hole
            return ring, outer, inner
    largest = int(np.argmax(sizes))
    rows, cols = boxes[largest]
    corners = spec.pixel_to_world(np.array([rows.stop - 1, rows.start]), np.array([cols.start, cols.stop - 1]))
    (x0, y0), (x1, y1) = corners.min(axis=0), corners.max(axis=0)
    raise MapError(
        f"{spec.yaml_path}: no closed track found: no free region encloses a hole{note}; the largest, "
        f"{sizes[largest] * spec.resolution**2:.1f} m^2 over x {x0:.1f}..{x1:.1f} m, y {y0:.1f}..{y1:.1f} m, "
        f"goes around no infield (a wall across it, or a gap wider than those closed to the space behind a wall)"
    )
