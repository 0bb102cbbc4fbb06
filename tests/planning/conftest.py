import pytest

from .helpers import carton_scene, observation_of


@pytest.fixture(scope="session")
def scene():
    return carton_scene()


@pytest.fixture(scope="session")
def observation(scene):
    return observation_of(scene)
