"""The structured request context (docs/vlm.md, "The scene context") and the images that go with it.

``scene_context`` describes the perceived scene as the VLM sees it (gripper, workspace, each object's pose and
bounding-box size, deformables' keypoints) with the quantities a plan needs spelled out, so that a correct plan
takes arithmetic rather than geometry: the gripper's yaw (radians and degrees) beside its quaternion and the axis
its jaws close along (``jaw_axis``, a unit vector in the table frame, and ``jaw_axis_yaw_deg``, its angle from +x
in [0, 180)), per rigid object its yaw in degrees too, and per object its highest point
(``top_z``) and its extent along that jaw axis (``extent_along_jaw_axis``, what the opening must exceed to
grasp it); ``rollout_entry`` wraps the paper's rollout context of one proposal
with its proposal, initial snapshot, verdict and error. ``Figures`` collects the images of one request, downscaled
to a maximum side, and names them fig_0.png, fig_1.png, ... in the order the text mentions them.
Positions are metres in the world frame (z up, table top z = 0), quaternions (w, x, y, z), floats rounded to 4.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from simpact.actions.primitives import ActionProposal
from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.scene import ContainerSpec, DeformableObject, SceneSpec
from simpact.core.types import GripperState, Pose
from simpact.sim.context import rollout_context
from simpact.sim.protocol import Rollout, Snapshot, voxel_downsample
from simpact.vlm.protocol import Role, VLMRequest

CENTERLINE_POINTS = 20  # pd ropes: about this many ordered points along the centreline
KEYPOINT_VOXEL_M = 0.02
_PERCEPTION_ROLES = {"manipulated": "target", "support": "support", "obstacle": "obstacle", "reference": "reference"}


def _r(v, nd: int = 4) -> list[float]:
    return [round(float(x), nd) for x in np.asarray(v, float).ravel()]


def _centerline(points_m: np.ndarray) -> list[list[float]]:
    P = np.asarray(points_m, float)
    k = max(1, len(P) // CENTERLINE_POINTS)
    idx = list(range(0, len(P), k))
    if idx[-1] != len(P) - 1:
        idx.append(len(P) - 1)
    return [_r(P[i]) for i in idx]


def _deformable_context(d: DeformableObject, free_end: int | None, hidden_end_m: float | None = None) -> dict[str, Any]:
    P = d.points
    out: dict[str, Any] = {
        "kind": "deformable",
        "solver": d.solver,
        "material": d.material.model,
        "position": _r(P.mean(axis=0)),
        "keypoints": [_r(k) for k in voxel_downsample(P, KEYPOINT_VOXEL_M)],
        "bbox": {"min": _r(P.min(axis=0)), "max": _r(P.max(axis=0))},
    }
    if d.solver == "pd":
        out["centerline"] = _centerline(P)
        out["ends"] = [_r(P[0]), _r(P[-1])]
        if free_end is not None:
            out["free_end"] = int(free_end)
            if hidden_end_m:  # only then: a fully seen rope's context stays as it was
                out["free_end_out_of_sight"] = {
                    "hidden_table_beyond_m": round(float(hidden_end_m), 3),
                    "note": "the rope runs on out of the camera's sight at this end (behind something nearer the "
                    "camera, such as the gripper): it may be longer than its points show, its real end "
                    "somewhere in the hidden stretch",
                }
    return out


def _container_context(c: ContainerSpec, pose: Pose) -> dict[str, Any]:
    """An open container's geometry (metres, degrees; frames as ``ContainerSpec``), with the way its opening faces
    as a world-frame unit direction in xy (``mouth_direction``; None for a tray walled on all sides)."""
    out: dict[str, Any] = {
        "open_side": c.open_side,
        "wall_thickness": round(c.wall_thickness_m, 4),
        "floor_height": round(c.floor_height_m, 4),
        "ramp_length": round(c.ramp_length_m, 4),
        "wing_count": c.wing_count,
        "wing_length": round(c.wing_length_m, 4),
        "wing_angle_deg": None if c.wing_angle_deg is None else round(c.wing_angle_deg, 2),
        "mouth_direction": None,
    }
    if c.open_axis_obj is not None:
        d = (geo.quat_to_matrix(pose.q) @ np.asarray(c.open_axis_obj))[:2]
        out["mouth_direction"] = _r(d / max(float(np.linalg.norm(d)), 1e-9))
    return out


JAW_AXIS_LOCAL = np.array([0.0, 1.0, 0.0])  # the fingers open and close along the gripper's y axis (core.scene)


def jaw_axis(q_wxyz) -> np.ndarray:
    """The jaws' closing axis in the table frame, signed so that it points to +y (to +x when along x)."""
    a = geo.quat_to_matrix(np.asarray(q_wxyz, float)) @ JAW_AXIS_LOCAL
    if a[1] < -1e-9 or (abs(a[1]) <= 1e-9 and a[0] < 0):
        a = -a
    return a


def rigid_extent_m(shape: str, q_wxyz, size_m, axis) -> float:
    """Width of a rigid object along the unit ``axis`` (table frame): its oriented box for boxes and meshes,
    the round body for cylinders, bowls and spheres."""
    R = geo.quat_to_matrix(np.asarray(q_wxyz, float))
    u, size = np.asarray(axis, float), np.asarray(size_m, float)
    if shape == "sphere":
        return float(size[0])
    if shape in ("cylinder", "bowl"):
        c = abs(float(u @ R[:, 2]))
        return float(size[0] * np.sqrt(max(0.0, 1.0 - c * c)) + size[2] * c)
    return float(np.sum(np.abs(u @ R) * size))


def rigid_top_z(shape: str, position, q_wxyz, size_m) -> float:
    """Height of a rigid object's highest point above the table (z up, table top z = 0)."""
    up = np.array([0.0, 0.0, 1.0])
    return float(np.asarray(position, float)[2] + rigid_extent_m(shape, q_wxyz, size_m, up) / 2)


def tool_context(tool: str) -> dict[str, Any]:
    """The hand's footprint for a gripper pointing down (metres; along/across the jaw axis, heights from the TCP):
    what a plan must keep clear of neighbours, not only the jaws' opening (simpact.sim.gripper_geometry)."""
    from simpact.sim import gripper_geometry as gg

    jaw = gg.JAWS[tool]
    px, py, pz = gg.PALM_HALF_EXTENTS_M
    fx, fy, fz = jaw.half_extents_m
    return {
        "kind": tool,
        "palm": {
            "length_along_jaw_axis": round(2 * py, 4),
            "width_across_jaw_axis": round(2 * px, 4),
            "bottom_above_tcp": round(-gg.PALM_Z_CENTER_M - pz, 4),
        },
        "fingers": {
            "width_across_jaw_axis": round(2 * fx, 4),
            "thickness_along_jaw_axis": round(2 * fy, 4),
            "tip_below_tcp": round(jaw.z_center_m + fz, 4),
        },
    }


def image_directions(T_world_cam: np.ndarray, K, at_m: np.ndarray) -> dict[str, str]:
    """Which way the table's +x and +y point in the image ("up", "down", "left", "right" or a diagonal such as
    "down-left"), projected at ``at_m`` (table frame); the rollout screenshots are rendered from the same camera."""
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, float))

    def px(p):
        return K.project((T_cam_world[:3, :3] @ p + T_cam_world[:3, 3])[None])[0]

    out = {}
    for name, d in (("+x", (0.05, 0.0, 0.0)), ("+y", (0.0, 0.05, 0.0))):
        du, dv = px(at_m + np.array(d)) - px(at_m)
        h, v = ("right" if du > 0 else "left"), ("down" if dv > 0 else "up")
        major = h if abs(du) >= abs(dv) else v
        # a diagonal (the minor part at least 40 % of the major) names both: "down-left"
        out[name] = f"{v}-{h}" if min(abs(du), abs(dv)) >= 0.4 * max(abs(du), abs(dv)) else major
    return out


def scene_context(
    scene: SceneSpec,
    observation: Observation | None = None,
    *,
    roles: Mapping[str, str] | None = None,
    free_ends: Mapping[str, int] | None = None,
    hidden_ends: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """The "scene" context: gripper (from the observation's proprioception, else the scene's start; its yaw and
    jaw axis as well as its quaternion), workspace, table height, every object (with ``top_z`` and
    ``extent_along_jaw_axis``) and the camera (``T_world_cam``, OpenCV axes; an addition to the binding format);
    ``roles`` maps object names to target/support/obstacle/reference; ``hidden_ends`` a rope to the table hidden
    beyond its free end (``PerceivedScene.rope_hidden_end_m``). An open container also gets ``container``
    (its opening, walls, floor, ramp and wings; an addition to the binding format)."""
    g = (
        observation.gripper
        if observation is not None
        else GripperState(pose=scene.gripper.start, width_m=scene.gripper.start_width_m)
    )
    axis = jaw_axis(g.pose.quat_wxyz)
    objects: dict[str, Any] = {}
    for o in scene.objects:
        yaw = float(geo.quat_to_rpy(o.pose.q)[2])
        objects[o.name] = {
            "kind": "rigid",
            "shape": o.shape,
            "position": _r(o.pose.position),
            "orientation": _r(o.pose.quat_wxyz),
            "yaw": round(yaw, 4),
            "yaw_deg": round(float(np.degrees(yaw)), 2),
            "size": _r(o.size_m),
            "top_z": round(rigid_top_z(o.shape, o.pose.position, o.pose.quat_wxyz, o.size_m), 4),
            "extent_along_jaw_axis": round(rigid_extent_m(o.shape, o.pose.quat_wxyz, o.size_m, axis), 4),
        }
        if o.container is not None:
            objects[o.name]["container"] = _container_context(o.container, o.pose)
    for d in scene.deformables:
        objects[d.name] = _deformable_context(d, (free_ends or {}).get(d.name), (hidden_ends or {}).get(d.name))
        P = d.points
        objects[d.name]["top_z"] = round(float(P[:, 2].max()), 4)
        proj = P @ axis
        objects[d.name]["extent_along_jaw_axis"] = round(float(proj.max() - proj.min()), 4)
    ws = observation.workspace if observation is not None else scene.workspace
    gyaw = float(geo.quat_to_rpy(np.asarray(g.pose.quat_wxyz, float))[2])
    ctx: dict[str, Any] = {
        "gripper": {
            "position": _r(g.pose.position),
            "orientation": _r(g.pose.quat_wxyz),
            "yaw": round(gyaw, 4),
            "yaw_deg": round(float(np.degrees(gyaw)), 2),
            "jaw_axis": _r(axis),
            "jaw_axis_yaw_deg": round(float(np.degrees(np.arctan2(axis[1], axis[0]))) % 180.0, 2),
            "width": round(g.width_m, 4),
            "tool": tool_context(scene.gripper.tool),
        },
        "workspace": {k: _r(v) for k, v in ws.as_context().items()},
        "table_z": 0.0,
        "objects": objects,
    }
    if roles:
        ctx["object_roles"] = {n: r for n, r in roles.items() if n in objects}
    cam = observation.camera if observation is not None else (scene.cameras[0] if scene.cameras else None)
    if cam is not None:  # additive to the binding format: where the image's axes lie (the offline stand-in needs it)
        K = cam.intrinsics
        ctx["camera"] = {
            "T_world_cam": [_r(row) for row in cam.T],
            "intrinsics": {
                "fx": round(K.fx, 4),
                "fy": round(K.fy, 4),
                "cx": round(K.cx, 4),
                "cy": round(K.cy, 4),
                "width": K.width,
                "height": K.height,
            },
            "image_directions": image_directions(
                cam.T, K, np.array([*(np.mean(ctx["workspace"][a]) for a in "xy"), 0.0])
            ),
        }
    return ctx


def perceived_roles(perceived: Any) -> dict[str, str]:
    """Object roles from a ``PerceivedScene`` (its diagnostics), mapped onto the context's vocabulary."""
    out = {}
    for o in getattr(perceived, "objects", ()):
        out[o.name] = _PERCEPTION_ROLES.get(getattr(o, "role", ""), "reference")
    return out


def perceived_free_ends(perceived: Any) -> dict[str, int]:
    """Perception orders rope particles so that particle 0 is the free end it identified."""
    return {name: 0 for name in getattr(perceived, "rope_free_end", {})}


def perceived_labels(perceived: Any) -> dict[str, Any]:
    """What perception tells the context beyond the scene: roles, rope free ends and, only where there is one, a
    free end that runs out of sight (saved as ``scene/labels.json``: a resumed run rebuilds the same context)."""
    labels: dict[str, Any] = {"roles": perceived_roles(perceived), "free_ends": perceived_free_ends(perceived)}
    if hidden := dict(getattr(perceived, "rope_hidden_end_m", {}) or {}):
        labels["hidden_ends"] = hidden
    return labels


class Figures:
    """The images of one request, downscaled to ``max_side_px`` and named fig_0.png, fig_1.png, ... in order."""

    def __init__(self, max_side_px: int, memo: dict[int, tuple[Any, Any]] | None = None):
        self.max_side_px = max_side_px
        self.images: list[np.ndarray] = []
        self.names: list[str] = []
        self._memo = memo if memo is not None else {}  # id(image) -> (image, downscaled), shared across requests

    def add(self, image: np.ndarray | None) -> str | None:
        if image is None:
            return None
        from simpact.vlm.images import downscale

        hit = self._memo.get(id(image))
        if hit is None or hit[0] is not image:
            hit = self._memo[id(image)] = (image, downscale(image, self.max_side_px))
        name = f"fig_{len(self.images)}.png"
        self.images.append(hit[1])
        self.names.append(name)
        return name

    def request(
        self, role: Role, prompt: tuple[str, str], schema: type, context: dict[str, Any], repeat: int = 0
    ) -> VLMRequest:
        """A request of ``role`` with ``prompt`` (system, text), these images and the structured ``context``."""
        system, text = prompt
        return VLMRequest(
            role=role,
            system=system,
            text=text,
            images=tuple(self.images),
            image_names=tuple(self.names),
            schema=schema,
            repeat=repeat,
            context=context,
        )


def _snapshot_context(s: Snapshot, ropes: set[str], shot: str | None, names: Sequence[str]) -> dict[str, Any]:
    d = s.to_context(shot)
    d["objects"] = {n: o for n, o in d["objects"].items() if n in names}
    for n in ropes & set(d["objects"]):
        P = s.objects[n].particles_m
        if P is not None and len(P) >= 2:
            d["objects"][n]["centerline"] = _centerline(P)
    return d


def proposal_json(proposal: ActionProposal) -> dict[str, Any]:
    """The paper's proposal JSON: description and action dicts (type, parameters, reasoning)."""
    return {
        "description": proposal.description,
        "action_sequence": [a.model_dump(mode="json") for a in proposal.action_sequence],
    }


def rollout_entry(
    index: int,
    proposal: ActionProposal | None,
    rollout: Rollout | None,
    scene: SceneSpec,
    *,
    verdict: Mapping[str, Any] | None = None,
    error: str | None = None,
    timestamp: str = "",
    figures: Figures | None = None,
    final_only: bool = False,
) -> dict[str, Any]:
    """One RolloutEntry. Screenshots go into ``figures`` (when given) and are named by their fig_i.png there;
    ``final_only`` attaches only the last snapshot's screenshot (judge, select)."""
    entry: dict[str, Any] = {
        "index": index,
        "proposal": proposal_json(proposal) if proposal is not None else None,
        "context": None,
        "initial": None,
        "verdict": dict(verdict) if verdict is not None else None,
        "error": error,
    }
    if rollout is None:
        return entry
    names = scene.object_names
    ropes = {d.name for d in scene.deformables if d.solver == "pd"}
    ctx = rollout_context(rollout, names, timestamp=timestamp or "0", screenshots=False)
    # The prompt carries no wall-clock time: it tells a VLM nothing and made every optimizer request of a run
    # unique, so a recorded transcript could never replay it (rollout.json on disk keeps the timestamp).
    ctx.pop("timestamp", None)
    snaps = []
    for i, s in enumerate(rollout.snapshots):
        want = figures is not None and (not final_only or i == len(rollout.snapshots) - 1)
        shot = figures.add(s.screenshot) if want and figures is not None else None
        snaps.append(_snapshot_context(s, ropes, shot, names))
    ctx["snapshots"] = snaps
    entry["context"] = ctx
    entry["initial"] = _snapshot_context(rollout.initial, ropes, None, names)
    return entry
