from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vehicle.model import VehicleModel, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
MARES = ROOT / "configs" / "vehicles" / "mares.yaml"

# the files that take longest, longest first (measured): the test workers take files in
# collection order, so these start first and the run does not end on one long file
LONGEST_FIRST = ("test_auv_run.py", "test_hil.py", "test_observers.py", "test_robustness.py",
                 "test_hil_parts.py", "test_ekf_consistency.py", "test_scenarios.py",
                 "test_mission_guidance.py", "test_campaign.py", "test_plots.py")


def pytest_collection_modifyitems(items) -> None:
    """Long files first; every file's tests stay in file order (stable sort)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(Path(str(it.fspath)).name, len(rank)))


@pytest.fixture(scope="session")
def mares_params():
    return load_vehicle(MARES)


@pytest.fixture(scope="session")
def mares(mares_params):
    return VehicleModel(mares_params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
