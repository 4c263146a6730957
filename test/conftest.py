"""Fixtures shared by the control tests (module-scoped, as they were in each module)."""

import pytest

from hubbeam_ros.rig import load_rig


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def coarse(rig):
    from hubbeam_ros.control.coarse import CoarseController

    return CoarseController(rig)
