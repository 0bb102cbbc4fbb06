"""``ContainerSpec``: an open container's description on a rigid object, validated and kept by scene.json."""

import numpy as np
import pytest
from pydantic import ValidationError

from simpact.core.scene import ContainerSpec, RigidObject, SceneSpec
from simpact.core.types import Pose

DUSTPAN = ContainerSpec(
    open_side="-x",
    wall_thickness_m=0.005,
    floor_height_m=0.003,
    ramp_length_m=0.03,
    wing_count=2,
    wing_length_m=0.08,
    wing_angle_deg=25.0,
)


def _tray(container: ContainerSpec | None, size=(0.12, 0.15, 0.035)) -> RigidObject:
    return RigidObject(
        name="tray", shape="box", size_m=size, pose=Pose.from_xyz_rpy((0.5, 0.0, 0.0175), yaw=0.3), container=container
    )


def test_a_container_round_trips_through_the_scene_file(tmp_path):
    """A scene with a dustpan and a closed tray saves and loads with both descriptions unchanged."""
    closed = ContainerSpec(wall_thickness_m=0.006, floor_height_m=0.004)
    scene = SceneSpec(objects=(_tray(DUSTPAN), _tray(closed).model_copy(update={"name": "closed"})))
    loaded = SceneSpec.load(scene.save(tmp_path / "scene"))
    assert loaded.object("tray").container == DUSTPAN and loaded.object("closed").container == closed


def test_an_object_without_a_container_stays_as_before():
    """The field is optional: absent from old scene files, None by default."""
    data = _tray(None).model_dump(mode="json")
    data.pop("container")
    assert RigidObject.model_validate(data).container is None


def test_the_open_axis_is_the_unit_vector_of_the_open_side():
    """ "-x" is (-1, 0, 0), "+y" is (0, 1, 0); a closed tray has none."""
    assert DUSTPAN.open_axis_obj == (-1.0, 0.0, 0.0)
    assert DUSTPAN.model_copy(update={"open_side": "+y"}).open_axis_obj == (0.0, 1.0, 0.0)
    assert ContainerSpec(wall_thickness_m=0.005).open_axis_obj is None
    np.testing.assert_allclose(np.linalg.norm(DUSTPAN.open_axis_obj), 1.0)


@pytest.mark.parametrize(
    "bad",
    [
        {"open_side": None, "ramp_length_m": 0.03, "wing_count": 0, "wing_length_m": 0.0, "wing_angle_deg": None},
        {"open_side": None},  # wings on a closed tray
        {"wing_angle_deg": None},  # wings without an angle
        {"wing_count": 0},  # a wing length and angle without wings
        {"open_side": "x"},
        {"wall_thickness_m": 0.0},
        {"wing_angle_deg": 95.0},
    ],
)
def test_inconsistent_container_descriptions_are_rejected(bad):
    """A closed tray has no ramp or wings; wing length and angle go with wing_count; axes and ranges are checked."""
    with pytest.raises(ValidationError):
        ContainerSpec.model_validate({**DUSTPAN.model_dump(), **bad})


def test_a_container_larger_than_its_object_is_rejected():
    """Walls thicker than half the footprint or a floor above the object's top fail on the object."""
    with pytest.raises(ValidationError, match="container"):
        _tray(DUSTPAN.model_copy(update={"wall_thickness_m": 0.07}))
    with pytest.raises(ValidationError, match="container"):
        _tray(DUSTPAN.model_copy(update={"floor_height_m": 0.04}))
