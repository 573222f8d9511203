"""Fixtures of the wire tests."""
import pytest


@pytest.fixture
def closing():
    """Register hubs/links/sockets to be closed (in reverse order) at the end of the test."""
    items = []
    yield items.append
    for it in reversed(items):
        it.close()
