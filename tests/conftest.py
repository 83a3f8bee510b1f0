"""Fixtures shared by every tier: where the real CMU data and the bundled takes live."""

import csv
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "tests" / "data"


def cmu_data_dir() -> Path:
    """../shared/data/cmu beside the checkout (CI lays shared/ there), or $ELD_CMU_DIR."""
    path = Path(os.environ.get("ELD_CMU_DIR", REPO.parent / "shared" / "data" / "cmu"))
    if not (path / "index.csv").exists():
        raise RuntimeError(f"CMU data not found at {path}: lay ../shared beside the checkout or set ELD_CMU_DIR")
    return path


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    return cmu_data_dir()


@pytest.fixture(scope="session")
def cmu_manifest(cmu_dir) -> dict[str, dict]:
    with open(cmu_dir / "manifest.csv", newline="") as handle:
        return {row["file"]: row for row in csv.DictReader(handle)}
