"""Shared paths for the tests: the real maps live beside the checkout in ../shared/maps."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_MAPS = REPO.parent / "shared" / "maps"

# Map YAML per real map of ../shared/maps.
REAL_MAPS = {
    "porto": SHARED_MAPS / "porto" / "porto.yaml",
    **{name: SHARED_MAPS / name / f"{name}.yaml" for name in ("f1_aut", "f1_esp", "f1_gbr", "f1_mco")},
    **{name: SHARED_MAPS / name / f"{name}_map.yaml" for name in ("Austin", "Catalunya", "Monza", "Silverstone", "Spielberg")},
}


@pytest.fixture(scope="session")
def shared_maps() -> Path:
    """The folder of real maps; the tests need it (CI places ../shared beside the clone)."""
    if not SHARED_MAPS.is_dir():
        pytest.fail(f"real maps not found at {SHARED_MAPS}")
    return SHARED_MAPS
