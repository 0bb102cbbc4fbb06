"""Q1-Q5 answers, clamping and fallbacks; the whole pipeline and the CLI on a rendered scene."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from synthetic import Prim, render

from simpact.core.scene import SceneSpec
from simpact.errors import PerceptionError, VLMError
from simpact.perception.objects import ObjectQuery
from simpact.perception.physics import MPMAnswer, RigidAnswer, physical_parameters
from simpact.perception.pipeline import identify_objects, perceive, write_scene_dir
from simpact.vlm.protocol import VLMReply

TASKS = {
    "Push the white carton forward to align horizontally with the others.": [
        ("white carton", "rigid", "box"),
        ("other cartons", "rigid", "box"),
    ],
    "Grasp the pink bowl at its edge and stack it with the blue bowl.": [
        ("pink bowl", "rigid", "bowl"),
        ("blue bowl", "rigid", "bowl"),
    ],
    "Make the red pocky box lean vertically against the brown box.": [
        ("red pocky box", "rigid", "box"),
        ("brown box", "rigid", "box"),
    ],
    "Grab the free end of the rope and arrange the rope to a U shape.": [("rope", "deformable", None)],
    "Squeeze the Play-Doh to a square shape with equal sides.": [("Play-Doh", "deformable", None)],
    "Push the orange bottle around the box to the image's bottom-right.": [
        ("orange bottle", "rigid", "cylinder"),
        ("box", "rigid", "box"),
    ],
    "Sweep the coffee beans into the purple box.": [
        ("coffee beans", "deformable", None),
        ("purple box", "rigid", "open_box"),
    ],
}


def offline_objects_answer(instruction: str):
    """Q1 as perception asks it without a VLM: through the default backend (the offline stand-in)."""
    from types import SimpleNamespace

    ans, src = identify_objects(SimpleNamespace(instruction=instruction, rgb=None), None)  # type: ignore[arg-type]
    assert src == "offline"
    return ans


def offline_physics_answer(question: str, name: str):
    """Q2-Q5 as perception asks them without a VLM."""
    from simpact.perception.physics import ask

    kind = "rigid" if question == "Q2" else "deformable"
    ans, src = ask(question, ObjectQuery(name=name, kind=kind), None, None)  # type: ignore[arg-type]
    assert src == "offline"
    return ans


@pytest.mark.parametrize("instruction", list(TASKS))
def test_offline_q1_parses_the_seven_task_instructions(instruction):
    """The offline Q1 answer names exactly the task's objects with their simulator class and shape."""
    got = [(o.name, o.kind, o.shape) for o in offline_objects_answer(instruction).objects]
    assert got == TASKS[instruction]


def test_plural_reference_becomes_a_group_query_like_the_manipulated_object():
    """'the others' is one plural reference query shaped like the white carton, members named other_carton_i."""
    q = offline_objects_answer("Push the white carton forward to align horizontally with the others.").objects[1]
    assert (q.plural, q.role, q.similar_to) == (True, "reference", "white carton")
    assert [q.member_name(i) for i in range(2)] == ["other_carton_0", "other_carton_1"]
    boxes = offline_objects_answer("Line the red box up with the other boxes.").objects[1]
    assert (boxes.name, boxes.member_name(0)) == ("other boxes", "other_box_0")


def test_offline_table_picks_solvers_and_materials_by_name():
    """Rope -> PD; Play-Doh -> MPM plasticine; coffee beans -> MPM sand with a friction angle."""
    assert offline_physics_answer("Q3", "rope").solver == "pd"
    assert offline_physics_answer("Q5", "Play-Doh").material == "plasticine"
    beans = offline_physics_answer("Q5", "coffee beans")
    assert beans.material == "sand" and beans.friction_angle_deg is not None
    assert offline_physics_answer("Q2", "red pocky box").mass_kg < offline_physics_answer("Q2", "brown box").mass_kg


class _Fake:
    name, model = "fake", "fake-1"

    def __init__(self, reply=None, exc=None):
        self.reply, self.exc, self.requests = reply, exc, []

    def complete(self, request):
        self.requests.append(request)
        if self.exc:
            raise self.exc
        return self.reply


def test_out_of_range_answers_are_clamped_and_recorded():
    """A 500 kg, friction 9 answer is clamped to 20 kg and 2.0, and both clamps are listed."""
    vlm = _Fake(VLMReply(text="", parsed=RigidAnswer(mass_kg=500.0, friction=9.0)))
    p = physical_parameters(ObjectQuery(name="white carton", kind="rigid"), vlm)
    assert (p.mass_kg, p.friction) == (20.0, 2.0)
    assert {(c.field, c.answered, c.clamped_to) for c in p.clamps} == {("mass_kg", 500.0, 20.0), ("friction", 9.0, 2.0)}
    assert vlm.requests[0].role == "physics" and vlm.requests[0].schema is RigidAnswer


def test_unusable_replies_fall_back_to_the_table_with_the_reason():
    """Unparseable text and a VLMError both yield the offline answer, marked as a fallback."""
    q = ObjectQuery(name="Play-Doh", kind="deformable")
    for vlm in (_Fake(VLMReply(text="I think it is soft")), _Fake(exc=VLMError("gave up"))):
        p = physical_parameters(q, vlm)
        assert p.material.model == "plasticine"
        assert all(src.startswith("offline-fallback") for _, src in p.sources)


def test_json_text_reply_is_used_when_parsed_is_missing():
    """A reply with valid JSON text but no parsed object is validated against the schema and used."""
    ans = MPMAnswer(material="foam", youngs_modulus_pa=1e4, poisson_ratio=0.7, density_kg_m3=50)
    vlm = _Fake(VLMReply(text=ans.model_dump_json()))
    p = physical_parameters(ObjectQuery(name="sponge", kind="deformable"), vlm)
    # Q3 gets the same text, which does not fit SolverAnswer: that answer falls back; Q5 is the VLM's.
    assert p.material.model == "foam" and p.material.poisson_ratio == 0.49
    assert dict(p.sources)["Q5"] == "vlm"


@pytest.mark.parametrize(
    "name,question,answer",
    [
        ("orange rope", "Q4", dict(youngs_modulus_pa=5e5, poisson_ratio=0.3, density_kg_m3=600.0, friction=0.9)),
        (
            "Play-Doh",
            "Q5",
            dict(
                material="plasticine",
                youngs_modulus_pa=2e5,
                poisson_ratio=0.4,
                density_kg_m3=1500.0,
                yield_stress_pa=3e3,
                friction=0.9,
            ),
        ),
    ],
)
def test_a_deformables_friction_answer_reaches_its_material(name, question, answer):
    """Q4 and Q5 ask for the friction against the table like Q2 does, and the answer is the material's (which the
    rope and MPM solvers use: tests/sim/test_parameters_reach_rollouts.py), not the 0.5 default."""
    from simpact.perception.physics import QUESTIONS

    assert "friction coefficient against a wooden table" in QUESTIONS[question]
    solver = "pd" if question == "Q4" else "mpm"

    class _Answers:
        name, model = "fake", "fake-1"

        def complete(self, request):
            if "decide whether to use" in request.text:
                return VLMReply(text=json.dumps({"solver": solver}))
            return VLMReply(text=json.dumps(answer))

    p = physical_parameters(ObjectQuery(name=name, kind="deformable"), _Answers())
    assert p.material.friction == 0.9 and dict(p.sources)[question] == "vlm"


def _two_box_obs():
    return render(
        [
            Prim("box", (0.06, 0.1, 0.12), (0.5, 0.0), 0.3, (0.8, 0.1, 0.1)),
            Prim("box", (0.12, 0.14, 0.08), (0.5, 0.14), 0.0, (0.55, 0.35, 0.2)),
            Prim("cylinder", (0.06, 0.06, 0.15), (0.6, -0.15), 0.0, (0.2, 0.7, 0.2)),
        ],
        instruction="Make the red pocky box lean vertically against the brown box.",
    )


def test_perceive_builds_a_scene_of_the_task_objects_only(tmp_path):
    """Both boxes enter the scene at their true place and size; the green distractor does not; files load."""
    perceived = perceive(_two_box_obs())
    sc = perceived.scene
    assert sc.object_names == ["red_pocky_box", "brown_box"]
    red = sc.object("red_pocky_box")
    np.testing.assert_allclose(red.pose.position, [0.5, 0.0, 0.06], atol=0.004)
    np.testing.assert_allclose(sorted(red.size_m), [0.06, 0.1, 0.12], rtol=0.05)
    # The scene is in the table frame: the camera moved by the measured frame (the identity up to depth noise).
    obs = _two_box_obs()
    np.testing.assert_allclose(sc.cameras[0].T, perceived.frame.T_table_world @ obs.camera.T, atol=1e-9)
    np.testing.assert_allclose(sc.cameras[0].T, obs.camera.T, atol=1e-3)
    d = write_scene_dir(perceived, tmp_path / "scene")
    assert SceneSpec.load(d).object_names == sc.object_names
    assert (d / "overlay.png").exists() and json.loads((d / "perception.json").read_text())["objects"]
    assert perceived.timings_s["total"] < 5.0


def test_a_table_offset_becomes_the_table_frame():
    """A table rendered 2 cm below z = 0: the table frame sits on it, and the box rests on z = 0 in the scene."""
    obs = render(
        [Prim("box", (0.06, 0.1, 0.1), (0.5, 0.0), 0.0, (0.8, 0.1, 0.1))],
        table_z_m=-0.02,
        instruction="Push the red box to the left.",
    )
    p = perceive(obs)
    np.testing.assert_allclose(p.frame.T_world_table[2, 3], -0.02, atol=0.001)
    assert p.summary()["frame"]["table_origin_world_m"][2] == pytest.approx(-0.02, abs=0.001)
    np.testing.assert_allclose(p.scene.object("red_box").pose.position[2], 0.05, atol=0.003)


def test_a_missing_manipulated_object_raises_perception_error():
    """An instruction naming an object that is not on the table fails with a PerceptionError."""
    obs = render([], instruction="Push the red box to the left.")
    with pytest.raises(PerceptionError, match="red box"):
        perceive(obs)


def test_cli_perceive_prints_one_json_object(tmp_path):
    """`simpact perceive OBS --out SCENE --json` writes the scene and prints one JSON object."""
    from simpact.cli.perceive import perceive_cmd

    obs_dir = _two_box_obs().save(tmp_path / "obs")
    res = CliRunner().invoke(perceive_cmd, [str(obs_dir), "--out", str(tmp_path / "scene"), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["ok"] and [o["name"] for o in out["objects"]] == ["red_pocky_box", "brown_box"]
    bad = CliRunner().invoke(perceive_cmd, [str(tmp_path / "scene"), "--out", str(tmp_path / "x"), "--json"])
    err = json.loads(bad.output)  # the one error shape of every command: {"ok", "error": type, "message"}
    assert bad.exit_code == 2 and err["ok"] is False and err["error"] == "ObservationError" and err["message"]
