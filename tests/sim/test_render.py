import numpy as np

from simpact.core.scene import RigidObject, SceneSpec, Table
from simpact.core.types import CameraIntrinsics, CameraSpec, Pose
from simpact.sim.mujoco.builder import compile_scene
from simpact.sim.mujoco.gl import mujoco
from simpact.sim.mujoco.render import OffscreenRenderer, SceneRenderer


def _scene(cam):
    box = RigidObject(name="box", shape="box", size_m=(0.1, 0.1, 0.1), pose=Pose(position=(0.55, 0.05, 0.05)))
    return SceneSpec(table=Table(size_xy_m=(2.0, 2.0)), objects=(box,), cameras=(cam,))


def _render_depth(cam):
    model, _ = compile_scene(_scene(cam), include_gripper=False)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with OffscreenRenderer(model, cam.intrinsics.width, cam.intrinsics.height) as r:
        return r.depth(data, cam.name), r.segmentation(data, cam.name), model


def test_depth_of_the_table_plane_matches_geometry_within_a_millimetre():
    """A camera 0.7 m above the table looking straight down sees depth 0.7 m on table pixels (1 mm)."""
    K = CameraIntrinsics.from_fovy(45, 160, 120)
    cam = CameraSpec.look_at((0.5, 0.0, 0.7), (0.5, 0.0001, 0.0), K)
    depth, seg, _ = _render_depth(cam)
    table = seg == 0  # world body: the table
    assert table.mean() > 0.5
    np.testing.assert_allclose(depth[table], 0.7, atol=1e-3)


def test_intrinsics_back_project_pixels_onto_the_right_world_points():
    """From an oblique, off-centre camera, back-projected table pixels land on z = 0 and box-top pixels on z = 0.1
    (within 2 mm)."""
    K = CameraIntrinsics(fx=150, fy=140, cx=85, cy=55, width=160, height=120)
    cam = CameraSpec.look_at((1.0, 0.3, 0.6), (0.5, 0.0, 0.0), K)
    depth, seg, model = _render_depth(cam)
    P = K.backproject(depth) @ cam.T[:3, :3].T + cam.T[:3, 3]
    table = seg == 0
    np.testing.assert_allclose(np.median(P[table][:, 2]), 0.0, atol=2e-3)
    assert np.percentile(np.abs(P[table][:, 2]), 90) < 2e-3
    box_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "box")
    top = (seg == box_id) & (np.abs(P[..., 2] - 0.1) < 0.004)
    assert top.sum() > 20
    np.testing.assert_allclose(P[top][:, :2].mean(0), [0.55, 0.05], atol=0.01)


def test_scene_renderer_draws_particles_in_the_same_view(carton_scene):
    """Particles passed to SceneRenderer appear as coloured pixels in the screenshot."""
    with SceneRenderer(carton_scene, 320, 240) as r:
        g = carton_scene.gripper
        empty = r.render(g.start.position, g.start.quat_wxyz, 0.1)
        pts = np.stack(np.meshgrid(np.linspace(0.3, 0.4, 8), np.linspace(-0.1, 0.1, 8), [0.01]), -1).reshape(-1, 3)
        drawn = r.render(
            g.start.position, g.start.quat_wxyz, 0.1, particles={"dough": pts}, particle_radius_m={"dough": 0.008}
        )
    assert empty.shape == (240, 320, 3)
    assert np.abs(drawn.astype(int) - empty.astype(int)).sum(-1).astype(bool).mean() > 0.005


def test_fast_screenshots_disable_shadows_and_multisampling(carton_scene):
    """The default renderer turns off what costs 20x on a software rasterizer."""
    model, _ = compile_scene(carton_scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with OffscreenRenderer(model, 160, 120) as r:
        r.rgb(data, 0)
        assert model.vis.quality.offsamples == 0
        assert r._r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] == 0
