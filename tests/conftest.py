"""Fixtures shared by every tier: where the real CMU data and the bundled takes live."""

import csv
import os
from pathlib import Path

import pytest

#: the project's own modules, as Python names them: in the repo, or installed as an extension (bl_ext.<repo>.)
PROJECT_MODULES = r"(bl_ext\.\w+\.)?(eld_blender|model_export|tools|demo|benchmarks|tests)(\.|$)"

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


def pytest_configure(config):
    """ELD_STRICT_WARNINGS=1 (the numpy 2 tiers): deprecations raised by the project's own code are errors."""
    if os.environ.get("ELD_STRICT_WARNINGS"):
        for category in ("DeprecationWarning", "PendingDeprecationWarning", "FutureWarning"):
            config.addinivalue_line("filterwarnings", f"error::{category}:{PROJECT_MODULES}")
        # The one known exception (later lines win): export.py asks for torch's TorchScript ONNX exporter
        # (dynamo=False) on purpose, since the dynamo exporter needs onnxscript and has broken on GRUs.
        config.addinivalue_line(
            "filterwarnings", "ignore:You are using the legacy TorchScript-based ONNX export:DeprecationWarning"
        )
