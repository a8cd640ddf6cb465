import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture
def root():
    """The workspace's root (for the Rust side of the agreement tests)."""
    return ROOT
