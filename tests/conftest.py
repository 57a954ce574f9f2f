"""Shared test settings: the device comes from WARPDEM_TEST_DEVICE (default "cpu"); the automatic step
rule of the stability suite from ``--timestep-rule`` (default "conservative", the library's default)."""

import os

import pytest
import warp as wp

from warpdem.solver.options import TIMESTEP_RULES

wp.config.quiet = True


def pytest_addoption(parser):
    # Runs tests/test_stability.py at either automatic step rule without a second CI job: CI keeps the
    # default, the frequency rule is checked on demand (docs/stability.md, "The suite at the frequency step").
    parser.addoption(
        "--timestep-rule",
        choices=TIMESTEP_RULES,
        default="conservative",
        help="SolverOptions.timestep of the stability tests at the automatic step (default: conservative)",
    )


@pytest.fixture(scope="session")
def device() -> str:
    name = os.environ.get("WARPDEM_TEST_DEVICE", "cpu")
    wp.init()
    if name.startswith("cuda") and not wp.is_cuda_available():
        pytest.skip("WARPDEM_TEST_DEVICE asks for CUDA, which is not available here")
    return name


@pytest.fixture(scope="session")
def timestep_rule(request) -> str:
    """The ``SolverOptions.timestep`` that tests stepping at the automatic step use (``--timestep-rule``)."""
    return request.config.getoption("--timestep-rule")
