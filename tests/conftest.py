"""Fixtures several test modules share."""

import pytest

from tests.helpers import TINY


@pytest.fixture
def world(tmp_path) -> str:
    """The path of a tiny scenario file (tests.helpers.TINY)."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)
