"""Shared pytest fixtures: every physics test runs on ``cpu`` and, when present, ``cuda:0``."""

import pytest
import warp as wp

wp.config.quiet = True
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    """The Warp device a test runs on."""
    return request.param
