"""Build a MuJoCo model from a ``SceneSpec`` with ``mujoco.MjSpec`` (no XML strings).

The gripper is a floating hand whose body frame is the TCP (see ``simpact.sim.gripper_geometry``), pulled
toward a mocap target by a soft weld (it is driven, not teleported: it lags under load and contacts push
back), with two position-controlled slide fingers whose force is capped at ``max_grip_force_n``.

Contact friction (docs/contacts.md): an object's ``friction`` is its coefficient against the table (Q2 asks for it
"against a wooden table"), two objects touching take the lower of their two coefficients, and the gripper's pads
and palm bring ``finger_friction`` to every contact they make. MuJoCo takes a contact's friction from the geom of
higher ``priority`` (the element-wise maximum on a tie), so the builder ranks geoms: the table lowest, objects by
``contact_priority`` (the lower the friction, the higher), the gripper highest.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import RigidObject, SceneSpec
from simpact.core.types import CameraSpec
from simpact.errors import ConfigError, SimulationError
from simpact.sim import gripper_geometry as gg
from simpact.sim.mujoco import shapes
from simpact.sim.mujoco.gl import mujoco

FINGER_KP = 2000.0  # N/m; with armature 0.1 kg and damping 20 N s/m the finger servo is well damped
FINGER_DAMPING = 20.0
FINGER_ARMATURE = 0.1
WELD_SOLREF = (0.02, 1.0)  # time constant of the hand's pull toward its target (s), damping ratio
_T_CV_TO_MJ = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes -> MuJoCo camera axes (looks along -z)
TABLE_PRIORITY = 0
GRIPPER_PRIORITY = 10_000  # above every contact_priority: the pads' friction wins against anything
_PRIORITY_STEPS_PER_UNIT = 1000  # frictions closer than 1e-3 tie (and then take their maximum)
_MAX_FRICTION = 5.0  # the scene's upper bound on any friction coefficient


def contact_priority(friction: float) -> int:
    """MuJoCo geom priority for a body of Coulomb coefficient ``friction`` (0 to 5): 1 for 5, up to 5001 for 0.

    A contact takes the friction of its higher-priority geom, so two bodies touching take the lower of their
    coefficients and any body beats the table (priority 0); the gripper (``GRIPPER_PRIORITY``) beats them all.
    """
    f = min(max(float(friction), 0.0), _MAX_FRICTION)
    return 1 + int(round((_MAX_FRICTION - f) * _PRIORITY_STEPS_PER_UNIT))


@dataclass(frozen=True)
class ModelIndex:
    """Addresses into a compiled model, resolved once."""

    object_body: dict[str, int]
    object_qpos: dict[str, int]  # -1 for fixed objects
    object_qvel: dict[str, int]
    hand_body: int
    hand_qpos: int
    hand_qvel: int
    finger_qpos: tuple[int, int]
    finger_act: tuple[int, int]
    mocap: int
    cameras: tuple[str, ...]
    body_names: tuple[str, ...] = field(default=())


def _set_scalar(obj, attr: str, value: float) -> None:
    """Set a joint property that is a scalar in MuJoCo 3.3 and a 3-vector (polynomial) in MuJoCo 4."""
    try:
        setattr(obj, attr, value)
    except TypeError:
        setattr(obj, attr, [value, 0.0, 0.0])


def _add_part(body, part: shapes.GeomPart, obj_name: str, i: int, spec, rgba, friction, mass=None):
    g = body.add_geom(name=f"{obj_name}_g{i}", pos=list(part.pos), quat=list(part.quat_wxyz), rgba=list(rgba))
    g.friction = [friction, 0.005, 0.0001]
    g.condim = 4
    g.priority = contact_priority(friction)
    if part.kind == "box":
        g.type, g.size = mujoco.mjtGeom.mjGEOM_BOX, list(part.size)
    elif part.kind == "cylinder":
        g.type, g.size = mujoco.mjtGeom.mjGEOM_CYLINDER, [*part.size, 0.0]
    elif part.kind == "sphere":
        g.type, g.size = mujoco.mjtGeom.mjGEOM_SPHERE, [part.size[0], 0.0, 0.0]
    else:
        mname = f"{obj_name}_m{i}"
        assert part.vertices is not None and part.faces is not None  # a mesh part always carries both
        spec.add_mesh(name=mname, uservert=part.vertices.ravel().tolist(), userface=part.faces.ravel().tolist())
        g.type, g.meshname = mujoco.mjtGeom.mjGEOM_MESH, mname
    if mass is not None:
        g.mass = mass
    return g


def object_parts(obj: RigidObject, scene: SceneSpec) -> list[shapes.GeomPart]:
    if obj.shape == "box":
        return [shapes.box_part(obj.size_m)]
    if obj.shape == "cylinder":
        return [shapes.cylinder_part(obj.size_m)]
    if obj.shape == "sphere":
        return [shapes.sphere_part(obj.size_m)]
    if obj.shape == "bowl":
        return shapes.bowl_parts(obj.size_m, obj.wall_thickness_m)
    if obj.mesh_file is None:
        raise ConfigError(f"object {obj.name!r} has shape 'mesh' but no mesh_file")
    return shapes.mesh_parts(scene.resolve(obj.mesh_file), tuple(scene.resolve(p) for p in obj.convex_parts))


def add_camera(parent, cam: CameraSpec):
    T = cam.T
    K = cam.intrinsics
    c = parent.add_camera(name=cam.name, pos=list(T[:3, 3]), quat=list(geo.matrix_to_quat(T[:3, :3] @ _T_CV_TO_MJ)))
    # Exact pinhole intrinsics (fx != fy or an off-centre principal point) via MuJoCo's sensor model.
    c.resolution = [K.width, K.height]
    c.sensor_size = [K.width * 1e-6, K.height * 1e-6]  # 1 micron pixels
    c.focal_pixel = [K.fx, K.fy]
    c.principal_pixel = [
        K.width / 2 - K.cx,
        K.height / 2 - K.cy,
    ]  # offset from centre, as measured by test_render  # MuJoCo image y points up
    return c


def default_camera(scene: SceneSpec) -> CameraSpec:
    """A tripod-like view from the robot's front-left, looking at the workspace centre."""
    from simpact.core.types import CameraIntrinsics

    ws = scene.workspace
    cx, cy = (ws.x[0] + ws.x[1]) / 2, (ws.y[0] + ws.y[1]) / 2
    return CameraSpec.look_at(
        eye=(cx + 0.55, cy + 0.35, 0.55),
        target=(cx, cy, 0.03),
        intrinsics=CameraIntrinsics.from_fovy(55.0, 640, 480),
        name="overview",
    )


def build_spec(scene: SceneSpec, *, include_gripper: bool = True) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "simpact_scene"
    opt = spec.option
    opt.timestep = scene.timestep_s
    opt.gravity = list(scene.gravity_m_s2)
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 5.0  # stiffer friction for grasps that do not creep
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]

    wb = spec.worldbody
    wb.add_light(name="sun", pos=[0.5, 0.0, 2.0], dir=[0.0, 0.0, -1.0], diffuse=[0.6, 0.6, 0.6])
    t = scene.table
    tg = wb.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[t.size_xy_m[0] / 2, t.size_xy_m[1] / 2, t.thickness_m / 2],
        pos=[t.center_xy_m[0], t.center_xy_m[1], -t.thickness_m / 2],
        rgba=list(t.rgba),
    )
    tg.friction = [t.friction, 0.005, 0.0001]  # only reached by bodies without a coefficient of their own
    tg.priority = TABLE_PRIORITY
    # A floor far below, visual only, so screenshots have a neutral background instead of black.
    wb.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[5, 5, 0.1],
        pos=[0, 0, -0.75],
        rgba=[0.62, 0.64, 0.66, 1.0],
        contype=0,
        conaffinity=0,
    )

    for obj in scene.objects:
        parts = object_parts(obj, scene)
        vol = sum(p.volume_m3 for p in parts) or 1.0
        parent = wb
        body = parent.add_body(name=obj.name, pos=list(obj.pose.position), quat=list(obj.pose.quat_wxyz))
        if not obj.fixed:
            body.add_freejoint(name=f"{obj.name}_free")
        for i, p in enumerate(parts):
            _add_part(body, p, obj.name, i, spec, obj.rgba, obj.friction, mass=obj.mass_kg * p.volume_m3 / vol)
        if any(abs(c) > 0 for c in obj.com_offset_m):
            sx, sy, sz = obj.size_m
            m = obj.mass_kg
            body.explicitinertial = True
            body.mass = m
            body.ipos = list(obj.com_offset_m)
            body.inertia = [m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12]

    for cam in scene.cameras or (default_camera(scene),):
        add_camera(wb, cam)

    if include_gripper:
        _add_gripper(spec, scene)
    return spec


def _add_gripper(spec: mujoco.MjSpec, scene: SceneSpec) -> None:
    g = scene.gripper
    jaw = gg.JAWS[g.tool]
    start = g.start
    wb = spec.worldbody
    wb.add_body(name="gripper_target", mocap=True, pos=list(start.position), quat=list(start.quat_wxyz))
    hand = wb.add_body(name="hand", pos=list(start.position), quat=list(start.quat_wxyz))
    hand.gravcomp = 1.0
    hand.add_freejoint(name="hand_free")
    palm = hand.add_geom(
        name="palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(gg.PALM_HALF_EXTENTS_M),
        pos=[0, 0, gg.PALM_Z_CENTER_M],
        rgba=[0.92, 0.92, 0.95, 1.0],
        mass=gg.HAND_MASS_KG,
    )
    palm.friction = [g.finger_friction, 0.005, 0.0001]
    palm.condim = 4  # the higher-priority geom's condim rules its contacts: keep the torsional friction
    palm.priority = GRIPPER_PRIORITY
    hx, hy, hz = jaw.half_extents_m
    for side, sign in (("right", 1.0), ("left", -1.0)):
        f = hand.add_body(name=f"finger_{side}", pos=[0, 0, jaw.z_center_m])
        f.gravcomp = 1.0
        j = f.add_joint(name=f"finger_{side}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, sign, 0])
        j.range = [0.0, 0.05]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        _set_scalar(j, "damping", FINGER_DAMPING)
        _set_scalar(j, "armature", FINGER_ARMATURE)
        j.ref = 0.0
        fg = f.add_geom(
            name=f"finger_{side}_pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx, hy, hz],
            pos=[0, sign * hy, 0],
            rgba=[0.2, 0.2, 0.22, 1.0],
            mass=gg.FINGER_MASS_KG,
        )
        fg.friction = [g.finger_friction, 0.02, 0.0001]
        fg.condim = 4
        fg.priority = GRIPPER_PRIORITY  # the pad's friction wins in its contacts
        a = spec.add_actuator(name=f"finger_{side}_act", target=f"finger_{side}_slide")
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=FINGER_KP)
        a.ctrlrange = [0.0, 0.05]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-g.max_grip_force_n, g.max_grip_force_n]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.add_exclude(bodyname1="finger_right", bodyname2="finger_left")
    eq = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD, name1="hand", name2="gripper_target", objtype=mujoco.mjtObj.mjOBJ_BODY
    )
    eq.solref = list(WELD_SOLREF)
    # anchor (3), relative position (3), relative quaternion (4), torque scale: the hand frame is the TCP.
    eq.data = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] + [0.0] * (len(eq.data) - 11)


def compile_scene(scene: SceneSpec, *, include_gripper: bool = True) -> tuple[mujoco.MjModel, ModelIndex]:
    try:
        spec = build_spec(scene, include_gripper=include_gripper)
        model = spec.compile()
    except Exception as exc:  # MjSpec raises ValueError with MuJoCo's message
        raise SimulationError(f"could not build the MuJoCo model of the scene: {exc}") from exc
    return model, index_model(model, scene, include_gripper)


def index_model(model: mujoco.MjModel, scene: SceneSpec, include_gripper: bool = True) -> ModelIndex:
    def bid(n):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)

    obj_body, obj_qpos, obj_qvel = {}, {}, {}
    for o in scene.objects:
        b = bid(o.name)
        obj_body[o.name] = b
        if o.fixed:
            obj_qpos[o.name] = obj_qvel[o.name] = -1
        else:
            jid = model.body_jntadr[b]
            obj_qpos[o.name] = int(model.jnt_qposadr[jid])
            obj_qvel[o.name] = int(model.jnt_dofadr[jid])
    cams = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or "world" for i in range(model.nbody))
    if not include_gripper:
        return ModelIndex(obj_body, obj_qpos, obj_qvel, -1, -1, -1, (-1, -1), (-1, -1), -1, cams, names)
    hand = bid("hand")
    hj = model.body_jntadr[hand]
    fr = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "finger_right_slide")
    fl = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "finger_left_slide")
    ar = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "finger_right_act")
    al = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "finger_left_act")
    return ModelIndex(
        object_body=obj_body,
        object_qpos=obj_qpos,
        object_qvel=obj_qvel,
        hand_body=hand,
        hand_qpos=int(model.jnt_qposadr[hj]),
        hand_qvel=int(model.jnt_dofadr[hj]),
        finger_qpos=(int(model.jnt_qposadr[fr]), int(model.jnt_qposadr[fl])),
        finger_act=(ar, al),
        mocap=int(model.body_mocapid[bid("gripper_target")]),
        cameras=cams,
        body_names=names,
    )
