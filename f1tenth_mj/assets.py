"""Where the shipped car and track data live, and how a track name or map path is resolved."""

from __future__ import annotations

from pathlib import Path

ASSETS = Path(__file__).resolve().parent.parent / "assets"
CAR_DIR = ASSETS / "car"
TRACKS_DIR = ASSETS / "tracks"


def builtin_tracks() -> list[str]:
    """Names of the tracks shipped in assets/tracks/."""
    return sorted(p.parent.name for p in TRACKS_DIR.glob("*/map.yaml"))


def resolve_map(map_or_name) -> Path:
    """A map YAML path as given, or the YAML of the built-in track of that name."""
    path = Path(map_or_name)
    if path.suffix in (".yaml", ".yml"):
        return path
    candidate = TRACKS_DIR / str(map_or_name) / "map.yaml"
    if candidate.is_file():
        return candidate
    raise ValueError(
        f"unknown track {map_or_name!r}: not a map YAML path, and not a built-in track "
        f"(built-in: {', '.join(builtin_tracks()) or 'none'})"
    )
