"""Identification from the executed attempt (ReplanConfig.identify): a box pushed fast enough to slide, whose
perceived friction (Q2) is wrong, against a "world" that is a second simulator with the true value."""

from __future__ import annotations

import json
from dataclasses import dataclass
from types import SimpleNamespace

import pytest

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.planning import replan as replan_mod
from simpact.planning.identify import IdentifyConfig, apply_parameters, identify, outcome_errors
from simpact.planning.memory import PerceptionMemory
from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
from simpact.planning.results import StepVerdict
from simpact.sim.factory import make_simulator
from simpact.sim.protocol import RecordOptions

from .helpers import RoleBackend


def _box_scene(friction: float, position=(0.45, 0.0, 0.025), yaw_quat=(1.0, 0.0, 0.0, 0.0)) -> SceneSpec:
    box = RigidObject(
        name="red_box",
        shape="box",
        size_m=(0.05, 0.05, 0.05),
        pose=Pose(position=position, quat_wxyz=yaw_quat),
        mass_kg=0.2,
        friction=friction,
    )
    return SceneSpec(objects=(box,))


def _wp(x: float, z: float, t: float) -> Waypoint:
    return Waypoint(pose=Pose(position=(x, 0.0, z), quat_wxyz=DOWNWARD_QUAT_WXYZ), gripper_width_m=0.0, duration_s=t)


# A fast push (8 cm in 0.15 s, about 0.5 m/s): the box slides on after the fingers stop, as far as its friction lets it.
PUSH = (_wp(0.38, 0.10, 0.5), _wp(0.38, 0.02, 0.5), _wp(0.46, 0.02, 0.15), _wp(0.46, 0.12, 0.3), _wp(0.46, 0.12, 0.6))
NO_PARALLEL = 0  # in-process rollouts: fast and deterministic in a test


def _rollout(scene: SceneSpec, waypoints=PUSH, state=None):
    sim = make_simulator(scene)
    r = sim.rollout(
        state if state is not None else sim.initial_state(), list(waypoints), RecordOptions(screenshots=False)
    )
    return sim, r


def _observed(scene: SceneSpec, snap) -> SceneSpec:
    """``scene`` (perceived parameters) with the objects where ``snap`` (the world's final state) has them."""
    objs = tuple(
        o.model_copy(
            update={
                "pose": Pose(
                    position=tuple(snap.objects[o.name].position_m), quat_wxyz=tuple(snap.objects[o.name].quat_wxyz)
                )
            }
        )
        for o in scene.objects
    )
    return scene.model_copy(update={"objects": objs})


def test_a_box_perceived_four_times_too_slippery_is_fitted_to_the_world_within_a_factor_of_two():
    perceived = _box_scene(0.2)
    _, predicted = _rollout(perceived)
    _, world = _rollout(_box_scene(0.7))
    ident = identify(perceived, PUSH, predicted, _observed(perceived, world.final), workers=NO_PARALLEL)
    assert ident.disagrees and ident.errors_before["red_box"].position_m > 0.05  # it slid several cm too far
    fitted = ident.fitted["red_box"]["friction"]
    assert 0.35 <= fitted <= 1.4
    assert ident.score_after is not None and ident.score_after < 0.5 * ident.score_before
    assert 1 <= len(ident.tried) <= IdentifyConfig().max_rollouts + IdentifyConfig().continue_rollouts


def test_nothing_is_tried_when_the_prediction_and_the_observation_agree():
    perceived = _box_scene(0.7)
    _, predicted = _rollout(perceived)
    _, world = _rollout(_box_scene(0.7))
    ident = identify(perceived, PUSH, predicted, _observed(perceived, world.final), workers=NO_PARALLEL)
    assert not ident.disagrees and ident.tried == () and ident.fitted == {}
    assert ident.to_json()["chosen"] is None


def test_a_disagreement_no_parameter_explains_keeps_the_parameters():
    """The box seen 4 cm to the side of where any friction or mass would put it: no candidate improves the match by
    the margin, so nothing is fitted (the record says why)."""
    perceived = _box_scene(0.7)
    _, predicted = _rollout(perceived)
    p = predicted.final.objects["red_box"].position_m
    observed = _box_scene(0.7, position=(float(p[0]), float(p[1]) + 0.04, float(p[2])))
    ident = identify(perceived, PUSH, predicted, observed, workers=NO_PARALLEL)
    assert ident.disagrees and ident.tried and ident.chosen is None and ident.fitted == {}
    assert "no candidate" in ident.reason


def test_a_box_turned_by_a_quarter_turn_of_its_square_footprint_agrees_in_yaw():
    scene = _box_scene(0.5)
    _, r = _rollout(scene, waypoints=(_wp(0.30, 0.2, 0.2),))
    quarter = (0.7071068, 0.0, 0.0, 0.7071068)  # 90 deg about z: the same square box
    p = tuple(float(v) for v in r.final.objects["red_box"].position_m)
    errors = outcome_errors(scene, r.final, _box_scene(0.5, position=p, yaw_quat=quarter))
    assert errors["red_box"].yaw_deg == pytest.approx(0.0, abs=0.1)
    tilted = (0.9659258, 0.0, 0.0, 0.2588190)  # 30 deg
    assert outcome_errors(scene, r.final, _box_scene(0.5, position=p, yaw_quat=tilted))[
        "red_box"
    ].yaw_deg == pytest.approx(30.0, abs=0.1)


def test_fitted_parameters_set_a_rope_material_and_are_validated():
    from simpact.core.scene import DeformableObject, Material

    rope = DeformableObject(
        name="rope",
        solver="pd",
        particles_m=((0.4, 0, 0.005), (0.42, 0, 0.005)),
        material=Material(model="rope", youngs_modulus_pa=1e6, friction=0.5),
    )
    scene = SceneSpec(deformables=(rope,))
    out = apply_parameters(
        scene, {"rope": {"material.friction": 0.9, "material.youngs_modulus_pa": 2e6}, "absent": {"friction": 1.0}}
    )
    assert out.deformables[0].material.friction == 0.9 and out.deformables[0].material.youngs_modulus_pa == 2e6
    with pytest.raises(ValueError):
        apply_parameters(scene, {"rope": {"material.friction": -1.0}})


def test_the_identification_config_refuses_a_factor_of_one():
    with pytest.raises(ValueError):
        IdentifyConfig(factors=(0.5, 1.0))


# --- the replanning loop -----------------------------------------------------------------------------------------
@dataclass
class _Exec:
    observation: object
    verdict: object = None
    failure: str | None = None


class _SimWorld:
    """A world that is a second simulator with the true friction; it shows the same picture every time (perception
    is replaced by the world's own state, with the perceived parameters)."""

    def __init__(self, true_friction: float, observation):
        self.sim = make_simulator(_box_scene(true_friction))
        self.state = self.sim.initial_state()
        self.final = None
        self.obs = observation

    def observe(self):
        return self.obs

    def execute(self, waypoints):
        r = self.sim.rollout(self.state, list(waypoints), RecordOptions(screenshots=False))
        self.state, self.final = r.final_state, r.final
        return _Exec(self.obs)

    def close(self):
        self.sim.close()


@dataclass
class _Perceived:
    scene: SceneSpec

    def summary(self):
        return {}


def _loop(monkeypatch, tmp_path, true_friction: float, observation, identify_on: bool = True):
    """Two attempts of a fixed push whose plans are simulated in the scene the loop gives them; the judge never
    says done. Returns the demo summary, the scenes each attempt planned in, and the run directory."""
    perceived_q2 = 0.2
    world = _SimWorld(true_friction, observation)
    planned: list[SceneSpec] = []

    def fake_plan(obs, *, scene=None, **_):
        s = scene if scene is not None else _box_scene(perceived_q2)
        planned.append(s)
        _, r = _rollout(s)
        return SimpleNamespace(
            scene=s,
            waypoints=PUSH,
            waypoints_table=PUSH,
            rollout=r,
            seconds={},
            vlm_calls=0,
            rollouts=1,
            vlm={},
            stopped=None,
            context={},
        )

    monkeypatch.setattr(replan_mod, "plan", fake_plan)
    monkeypatch.setattr(
        replan_mod,
        "perceive_scene",
        lambda obs, vlm, known=None: _Perceived(_observed(_box_scene(perceived_q2), world.final)),
    )
    monkeypatch.setattr(replan_mod, "judge_real", lambda *a, **k: StepVerdict(False, "not yet", 0.1, "judge"))
    cfg = ReplanConfig(
        max_attempts=2,
        identify=identify_on,
        planner=replan_mod.PlannerConfig(workers=NO_PARALLEL, perceive_with_vlm=False),
    )
    res = plan_and_execute(world, RoleBackend({}), cfg, run_dir=tmp_path / "run")
    world.close()
    return demo_summary(res), planned, tmp_path / "run"


def test_the_replan_after_an_attempt_that_slid_too_far_plans_with_the_identified_friction(
    monkeypatch, tmp_path, observation
):
    summary, planned, run = _loop(monkeypatch, tmp_path, 0.7, observation)
    assert [s.object("red_box").friction for s in planned][0] == 0.2
    assert 0.35 <= planned[1].object("red_box").friction <= 1.4
    record = json.loads((run / "attempt_1" / "identification.json").read_text())
    assert record["disagrees"] and record["chosen"]["parameter"] == "friction"
    assert record["errors_before"]["red_box"]["position_m"] > 0.05 and record["score_after"] < record["score_before"]
    assert record["candidates"] and record["fitted"] == {"red_box": {"friction": record["chosen"]["to"]}}
    assert summary["identification"][0]["fitted"] and summary["identification"][1] is None
    assert not (run / "attempt_2" / "identification.json").exists()  # no attempt follows the last one


def test_the_replan_keeps_the_perceived_friction_when_the_world_behaved_as_predicted(
    monkeypatch, tmp_path, observation
):
    summary, planned, run = _loop(monkeypatch, tmp_path, 0.2, observation)
    assert [s.object("red_box").friction for s in planned] == [0.2, 0.2]
    record = json.loads((run / "attempt_1" / "identification.json").read_text())
    assert record["disagrees"] is False and record["candidates"] == [] and record["fitted"] == {}


def test_without_identify_the_loop_neither_compares_nor_records(monkeypatch, tmp_path, observation):
    assert ReplanConfig().identify is False
    summary, planned, run = _loop(monkeypatch, tmp_path, 0.7, observation, identify_on=False)
    assert [s.object("red_box").friction for s in planned] == [0.2, 0.2]
    assert "identification" not in summary and "identification" not in summary["seconds"]
    assert not list(run.glob("attempt_*/identification.json"))


def test_the_memory_sets_identified_parameters_on_later_scenes():
    memory = PerceptionMemory()
    memory.identify({"red_box": {"friction": 0.8}})
    memory.identify({"red_box": {"mass_kg": 0.4}})
    scene = memory.apply_identified(_box_scene(0.2))
    assert scene.object("red_box").friction == 0.8 and scene.object("red_box").mass_kg == 0.4


def test_a_rope_lying_two_centimetres_from_its_prediction_disagrees_by_its_shape_and_varies_friction_and_stiffness():
    import numpy as np

    from simpact.core.scene import DeformableObject, Material
    from simpact.planning.identify import candidates
    from simpact.sim.protocol import Snapshot, deformable_snapshot

    line = np.column_stack([np.linspace(0.35, 0.55, 17), np.zeros(17), np.full(17, 0.005)])
    rope = DeformableObject(
        name="rope",
        solver="pd",
        particles_m=tuple(map(tuple, line)),
        material=Material(model="rope", youngs_modulus_pa=1e6, friction=0.5),
    )
    scene = SceneSpec(deformables=(rope,))
    snap = Snapshot(
        0, 1.0, np.zeros(3), np.array([1.0, 0, 0, 0]), 0.0, {"rope": deformable_snapshot(line, ordered=True)}
    )
    seen = scene.model_copy(
        update={"deformables": (rope.model_copy(update={"particles_m": tuple(map(tuple, line + [0.0, 0.02, 0.0]))}),)}
    )
    errors = outcome_errors(scene, snap, seen)
    assert errors["rope"].shape_m == pytest.approx(0.02, abs=1e-3) and errors["rope"].over(IdentifyConfig())
    tried = {(c.parameter, c.factor) for c in candidates(scene, ["rope"], IdentifyConfig())}
    assert {("material.friction", 0.5), ("material.youngs_modulus_pa", 2.0)} <= tried and len(tried) == 8


def test_the_second_round_follows_the_best_direction_geometrically_and_stops_at_the_range_end():
    """A stiffness guessed ten times too high needs more than the first round's quarter: the continuation goes
    on by the factor squared, cubed, ...; a friction already at its range's end has nowhere further to go."""
    from simpact.planning.identify import Candidate, continuation

    cfg = IdentifyConfig()
    stiff = Candidate("rope", "material.youngs_modulus_pa", 0.25, 1e6, 2.5e5)
    more = continuation(stiff, cfg, set())
    assert [c.factor for c in more] == [0.25**2, 0.25**3, 0.25**4][: cfg.continue_rollouts]
    assert [c.value for c in more] == pytest.approx([1e6 * c.factor for c in more])
    at_end = Candidate("red_box", "friction", 4.0, 0.5, 2.0)  # clamped to the range's 2.0
    assert continuation(at_end, cfg, set()) == []


def test_an_error_no_candidate_changes_is_left_out_and_does_not_hide_the_fit():
    """A second box far from the push, which re-perception put 40 cm away under the same name: no friction or mass
    moves it in the prediction, so its 27-tolerance error is left out, and the pushed box's friction is still fitted
    (with it in the score, the best candidate would cut the score by about 20 %, under the 25 % asked)."""

    def scene(friction: float, other_at=(0.45, 0.3, 0.025)) -> SceneSpec:
        s = _box_scene(friction)
        other = s.objects[0].model_copy(update={"name": "blue_box", "pose": Pose(position=other_at)})
        return s.model_copy(update={"objects": (*s.objects, other)})

    perceived = scene(0.2)
    _, predicted = _rollout(perceived)
    _, world = _rollout(scene(0.7))
    seen = _observed(perceived, world.final)
    seen = seen.model_copy(
        update={
            "objects": (
                seen.objects[0],
                seen.objects[1].model_copy(update={"pose": Pose(position=(0.45, -0.1, 0.025))}),
            )
        }
    )
    ident = identify(perceived, PUSH, predicted, seen, workers=NO_PARALLEL)
    assert ident.errors_before["blue_box"].position_m == pytest.approx(0.4, abs=1e-3)
    assert 0.35 <= ident.fitted.get("red_box", {}).get("friction", 0.2) <= 1.4
    assert ident.ignored == ("blue_box",) and "blue_box" in ident.to_json()["ignored"]
