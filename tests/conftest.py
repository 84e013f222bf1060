"""Suite-wide fixtures."""

import pytest


@pytest.fixture()
def tmp_path(tmp_path_factory):
    """A fresh directory whose path does not hold the test's name.

    pytest's own ``tmp_path`` is named after the test (``.../test_truncated__1_0/``), so an
    error message that quotes a path would satisfy ``match="truncated"`` whatever its reason
    said. Here the path is ``.../t0/``, ``.../t1/``: only the message's own words can match.
    """
    return tmp_path_factory.mktemp("t", numbered=True)
