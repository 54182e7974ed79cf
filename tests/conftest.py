"""Fixtures shared by the tests; the helper functions are in ``helpers.py``."""

from __future__ import annotations

import pytest
from helpers import make_odometry


@pytest.fixture
def odometry_root(tmp_path):
    return make_odometry(tmp_path / "odom")
