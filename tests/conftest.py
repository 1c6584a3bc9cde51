from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vehicle.model import VehicleModel, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
MARES = ROOT / "configs" / "vehicles" / "mares.yaml"


@pytest.fixture(scope="session")
def mares_params():
    return load_vehicle(MARES)


@pytest.fixture(scope="session")
def mares(mares_params):
    return VehicleModel(mares_params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
