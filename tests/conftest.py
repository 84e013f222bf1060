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


@pytest.fixture(scope="session")
def robot():
    """HRP-4's description (read-only, cached)."""
    from motionmesh.robots.registry import load_robot

    return load_robot("hrp4")


@pytest.fixture(scope="session")
def box_model(tmp_path_factory):
    """The box model of 3 generated demonstrations at the default learning settings, learned once
    for the controller's test files (a test that needs other settings defines its own)."""
    from learning.demos.generate import generate_demonstrations
    from learning.pipeline import learn
    from learning.settings import load_learn_settings

    files = generate_demonstrations("box", tmp_path_factory.mktemp("box_demos"), count=3, seed=0)
    return learn(files, "box", "hrp4", load_learn_settings())


@pytest.fixture()
def forget_given_files():
    """The robot folders and scenario files a test gives by path are forgotten after it (each
    registry is per process)."""
    import motionmesh.config as config
    from motionmesh.robots import registry

    before = dict(registry._FOLDERS), dict(config._SCENARIO_TEXTS)
    yield
    for known, saved in zip((registry._FOLDERS, config._SCENARIO_TEXTS), before):
        known.clear()
        known.update(saved)
    registry.load_robot.cache_clear()
