"""Shared test settings: the device comes from WARPDEM_TEST_DEVICE (default "cpu")."""

import os

import pytest
import warp as wp

wp.config.quiet = True


@pytest.fixture(scope="session")
def device() -> str:
    name = os.environ.get("WARPDEM_TEST_DEVICE", "cpu")
    wp.init()
    if name.startswith("cuda") and not wp.is_cuda_available():
        pytest.skip("WARPDEM_TEST_DEVICE asks for CUDA, which is not available here")
    return name
