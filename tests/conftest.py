"""Fixtures several test modules share."""

import pytest

from tests.helpers import TINY


@pytest.fixture
def world(tmp_path) -> str:
    """The path of a tiny scenario file (tests.helpers.TINY)."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled():
    """Compile the numba kernels once before any test (a fresh clone starts with an empty cache): a sweep
    under test then prints only its own lines, and its spawned workers load the cache instead of each
    compiling for minutes inside their wall-clock limit."""
    from quadplan.sweeps.bench import warm_kernels

    warm_kernels()
