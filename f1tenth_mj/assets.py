"""Where the shipped car and track data live, and how a track name or map path is resolved."""

from __future__ import annotations

import os
from pathlib import Path

ASSETS = Path(__file__).resolve().parent.parent / "assets"
CAR_DIR = ASSETS / "car"
TRACKS_DIR = ASSETS / "tracks"
MAPS_ENV = "F1TENTH_MJ_MAPS"
"""Environment variable naming folders of users' maps (separated by os.pathsep), searched after --maps-dir."""


def builtin_tracks() -> list[str]:
    """Names of the tracks shipped in assets/tracks/."""
    return sorted(p.parent.name for p in TRACKS_DIR.glob("*/map.yaml"))


def maps_dirs(maps_dir=None) -> list[Path]:
    """The folders searched for a user's map by name: `maps_dir` (if given), then those of $F1TENTH_MJ_MAPS."""
    dirs = [Path(maps_dir)] if maps_dir is not None else []
    return dirs + [Path(p) for p in os.environ.get(MAPS_ENV, "").split(os.pathsep) if p]


def resolve_map(map_or_name, maps_dir=None) -> Path:
    """A map YAML path as given; else the map NAME of a maps folder (DIR/NAME/NAME_map.yaml or DIR/NAME/NAME.yaml,
    folders as maps_dirs orders them), else the YAML of the built-in track of that name."""
    path = Path(map_or_name)
    if path.suffix in (".yaml", ".yml"):
        return path
    name = str(map_or_name)
    dirs = maps_dirs(maps_dir)
    # Only a plain folder name: "a/b" or ".." must not reach outside the maps folders.
    if name and Path(name).name == name and name not in (".", ".."):
        for folder in dirs:
            for candidate in (folder / name / f"{name}_map.yaml", folder / name / f"{name}.yaml"):
                if candidate.is_file():
                    return candidate
        candidate = TRACKS_DIR / name / "map.yaml"
        if candidate.is_file():
            return candidate
    folders = ", ".join(f"{d}" + ("" if d.is_dir() else " (no such folder)") for d in dirs)
    searched = f"; maps folders searched: {folders}" if dirs else f"; name your own maps with --maps-dir DIR or ${MAPS_ENV}"
    raise ValueError(
        f"unknown track {name!r}: not a map YAML path, and not a built-in track "
        f"(built-in: {', '.join(builtin_tracks()) or 'none'}){searched}"
    )


def track_argument(track, maps_dir=None) -> str:
    """A command line's --track as the runs record it: a YAML path or built-in name as given, a user's map name
    as the path of its YAML (so that a resumed run or a results folder finds it without the maps folder)."""
    path = resolve_map(track, maps_dir)
    return str(track) if Path(str(track)).suffix in (".yaml", ".yml") or path.parent.parent == TRACKS_DIR else str(path)
