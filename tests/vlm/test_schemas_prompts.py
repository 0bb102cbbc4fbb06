"""Wire schemas (strict form, converters, validators) and the prompt templates."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from simpact.actions.primitives import GripperControl, MoveDelta, Push
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.errors import ActionError, ActionParseError, ConfigError, WorkspaceViolation
from simpact.vlm import prompts
from simpact.vlm.schemas import (
    PHYSICS_SCHEMAS,
    ROLE_SCHEMAS,
    MPMParamsWire,
    OptimizeProposalSetWire,
    SampleProposalSetWire,
    action_validator,
    select_validator,
    strict_json_schema,
    to_proposal_set,
)

REPO = Path(__file__).resolve().parents[2]
# The paper sits beside the repository (../shared/paper/simpact.tex); its list of primitives is kept as an
# excerpt, so that the prompt check runs on every machine and the excerpt is checked against the paper where found.
PAPER = Path(os.environ.get("SIMPACT_PAPER", REPO.parent / "shared" / "paper" / "simpact.tex"))
PRIMITIVES_EXCERPT = REPO / "tests" / "fixtures" / "paper" / "primitives.tex"


def latex_items(tex: str) -> list[str]:
    """The ``\\item`` lines of a LaTeX list as plain text: ``\\texttt{X}`` -> X,
    ``$\\delta_{\\text{yaw}}$`` -> delta_yaw."""
    out = []
    for line in tex.splitlines():
        line = line.strip()
        if not line.startswith("\\item"):
            continue
        t = line[len("\\item") :].strip()
        t = re.sub(r"\\texttt\{([^}]*)\}", r"\1", t)
        t = re.sub(r"\\text\{([^}]*)\}", r"\1", t)
        t = re.sub(r"\\delta_\{?([A-Za-z]+)\}?", r"delta_\1", t)
        out.append(t.replace("$", ""))
    return out


def _walk(node, path="$"):
    if isinstance(node, dict):
        yield path, node
        for k, v in node.items():
            yield from _walk(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _walk(v, f"{path}[{i}]")


@pytest.mark.parametrize(
    "schema", list(ROLE_SCHEMAS.values()) + list(PHYSICS_SCHEMAS.values()), ids=lambda s: s.__name__
)
def test_every_wire_schema_is_strict(schema):
    """Every object requires all its properties and forbids others; no $ref, $defs, default or title remain."""
    js = strict_json_schema(schema)
    assert js["type"] == "object"
    for path, node in _walk(js):
        assert not {"$ref", "$defs", "default", "title"} & set(node), path
        if node.get("type") == "object":
            assert node["additionalProperties"] is False, path
            assert set(node["required"]) == set(node["properties"]), path


def test_sample_wire_lists_the_seven_primitives_and_nullable_fields():
    """The sampling schema's type enum is the paper's seven primitives; unused numeric fields accept null."""
    item = strict_json_schema(SampleProposalSetWire)["properties"]["action_proposals"]["items"]
    act = item["properties"]["action_sequence"]["items"]["properties"]
    assert act["type"]["enum"] == ["PUSH", "LIFT", "DESCEND", "GRASP", "RELEASE", "ROTATE", "MOVE"]
    assert {"type": "null"} in act["delta_x"]["anyOf"]
    opt = strict_json_schema(OptimizeProposalSetWire)["properties"]["action_proposals"]["items"]
    assert opt["properties"]["action_sequence"]["items"]["properties"]["type"]["enum"] == ["move", "gripper_control"]


def test_wire_answers_convert_to_proposal_sets_with_nulls_dropped():
    """Null fields vanish; each primitive keeps its own parameters; optimizer actions become MoveDelta and
    GripperControl."""
    w = SampleProposalSetWire.model_validate(
        {
            "action_proposals": [
                {
                    "description": "d",
                    "action_sequence": [
                        {
                            "type": "PUSH",
                            "delta_x": 0.1,
                            "delta_y": None,
                            "delta_z": None,
                            "delta_yaw": None,
                            "width": None,
                            "reasoning": "r",
                        }
                    ],
                }
            ]
        }
    )
    a = to_proposal_set(w).action_proposals[0].action_sequence[0]
    assert a == Push(delta_x=0.1, delta_y=0.0, reasoning="r")
    o = OptimizeProposalSetWire.model_validate(
        {
            "action_proposals": [
                {
                    "action_sequence": [
                        {"type": "move", "delta_z": -0.05, "delta_yaw": 0.3},
                        {"type": "gripper_control", "width": 0.02},
                    ]
                }
            ]
        }
    )
    seq = to_proposal_set(o).action_proposals[0].action_sequence
    assert isinstance(seq[0], MoveDelta) and seq[0].delta_yaw == pytest.approx(0.3)
    assert seq[1] == GripperControl(width=0.02)


def test_a_width_outside_0_to_0_1_is_rejected_by_the_wire_model():
    """GRASP width 0.5 m fails validation (the policy turns this into a repair)."""
    with pytest.raises(ValueError, match="less than or equal to 0.1"):
        SampleProposalSetWire.model_validate(
            {"action_proposals": [{"action_sequence": [{"type": "GRASP", "width": 0.5}]}]}
        )


def test_the_action_validator_enforces_the_workspace_and_the_count():
    """A LIFT beyond z_max raises WorkspaceViolation naming the proposal; a wrong count raises ActionError."""
    start = GripperState(pose=Pose(position=(0.5, 0.0, 0.3)), width_m=0.1)
    check = action_validator("sample", start=start, workspace=WorkspaceLimits(), expected_count=1)
    ok = {"action_proposals": [{"action_sequence": [{"type": "LIFT", "delta_z": 0.1}]}]}
    check(SampleProposalSetWire.model_validate(ok))
    high = {"action_proposals": [{"action_sequence": [{"type": "LIFT", "delta_z": 0.4}]}]}
    with pytest.raises(WorkspaceViolation, match="proposal 0: action 0"):
        check(SampleProposalSetWire.model_validate(high))
    with pytest.raises(ActionError, match="exactly 1"):
        check(SampleProposalSetWire.model_validate({"action_proposals": ok["action_proposals"] * 2}))


def test_the_action_validator_rejects_the_other_roles_primitives():
    """An optimizer answer given as a dict with PUSH is rejected by the optimize validator."""
    with pytest.raises(ActionParseError, match="not allowed"):
        action_validator("optimize")({"action_proposals": [{"action_sequence": [{"type": "PUSH", "delta_x": 0.1}]}]})


def test_select_validator_bounds_the_index():
    """best_index must lie in the group."""
    from simpact.vlm.schemas import SelectWire

    select_validator(6)(SelectWire(best_index=5))
    with pytest.raises(ActionError, match=r"\[0, 5\]"):
        select_validator(6)(SelectWire(best_index=6))


def test_q5_optional_fields_and_material_enum():
    """Q5 accepts a missing friction angle and rejects a material outside the paper's five."""
    m = MPMParamsWire.model_validate(
        {
            "material": "plasticine",
            "youngs_modulus_pa": 5e5,
            "poisson_ratio": 0.3,
            "density_kg_m3": 1500,
            "yield_stress_pa": 2e3,
        }
    )
    assert m.friction_angle_deg is None
    with pytest.raises(ValueError):
        MPMParamsWire.model_validate({**m.model_dump(), "material": "rubber"})


# ---- prompts -----------------------------------------------------------------------------------------------
def test_the_sampling_prompt_lists_the_papers_primitive_definitions_and_the_count():
    """Every primitive definition of the paper's list appears word for word; '#' became the number of proposals."""
    system, user = prompts.sample_prompt("push the box", {"gripper": {"position": [0.5, 0, 0.3]}}, 4)
    items = latex_items(PRIMITIVES_EXCERPT.read_text())
    assert [i.split("(")[0].split(":")[0] for i in items] == [
        "PUSH",
        "LIFT",
        "DESCEND",
        "GRASP",
        "RELEASE",
        "ROTATE",
        "MOVE",
    ]
    missing = [i for i in items if f"- {i}" not in system.splitlines()]
    assert not missing, f"the sampling prompt lacks the paper's definitions: {missing}"
    assert "propose 4 different, plausible action plans" in system and "containing 4 entries" in system
    assert "#" not in system.replace("##", "")
    assert '"type":"MOVE", "delta_x":float, "delta_y":float, "delta_z":float' in system
    assert "push the box" in user and "fig_0.png" in user and '"position"' in user


def test_the_latex_list_reader_turns_items_into_the_prompts_plain_text():
    """``latex_items`` reads the paper's markup as the prompt writes it."""
    tex = (
        "\\begin{itemize}\n  \\item \\texttt{ROTATE}($\\delta_{\\text{yaw}}$): by $\\delta_{\\text{yaw}}$ "
        "about $z$.\n\\end{itemize}"
    )
    assert latex_items(tex) == ["ROTATE(delta_yaw): by delta_yaw about z."]


def test_the_primitives_excerpt_is_the_papers_own_text():
    """The committed excerpt is a verbatim part of the paper beside the repository (where it is found)."""
    if not PAPER.exists():
        if os.environ.get("SIMPACT_REQUIRE_PAPER"):
            pytest.fail(f"the paper is not at {PAPER} (SIMPACT_REQUIRE_PAPER is set): set SIMPACT_PAPER to it")
        pytest.skip(f"no paper at {PAPER} (set SIMPACT_PAPER); the prompt is checked against the committed excerpt")
    assert PRIMITIVES_EXCERPT.read_text() in PAPER.read_text()


def test_the_optimization_prompt_has_the_three_steps_screenshot_names_and_formats():
    """l_opt: analyze / infer / propose, fig_0.png naming, the move and gripper_control formats, one entry."""
    system, user = prompts.optimize_prompt("pivot the box", {"workspace": {}}, [{"verdict": False}, {"verdict": True}])
    for s in (
        "Analyze Rollouts",
        "Infer Logic & Physics",
        "Propose Optimized Plan",
        "fig_0.png",
        "exactly one entry",
        '"type":"move"',
        '"type":"gripper_control"',
        "sim2real",
    ):
        assert s in system, s
    assert "Rollout 0:" in user and "Rollout 1:" in user and "2 in total" in user


def test_judge_select_verify_prompts_fill_their_fields():
    """The other roles' prompts render with their fields and name their JSON keys."""
    out = prompts.judge_outcome({"objects": {}}, {"objects": {"bowl": {"position": [0.5, 0, 0.03]}}}, {"a|b": True})
    s, u = prompts.judge_prompt("stack the bowls", {"objects": {"bowl": {"size": [0.12, 0.12, 0.06]}}}, out)
    assert '"success"' in s and "stack the bowls" in u
    assert '"size"' in u and '"a|b": true' in u and '"final"' in u  # the scene before, the outcome, contacts
    s, u = prompts.select_prompt("x", {"objects": {}}, [{}] * 6)
    assert "group of 6" in s and "from 0 to 5" in s and '"best_index"' in s
    s, u = prompts.verify_prompt("x", {}, {"description": "d", "action_sequence": []})
    assert "Without any simulation" in s and '"description": "d"' in u


def test_the_physics_questions_follow_the_paper():
    """Q1-Q5 carry the paper's wording and fill the instruction or the object."""
    _, q1 = prompts.physics_prompt("Q1", instruction="push the brown box")
    assert "Identify the objects that need to be manipulated" in q1 and "push the brown box" in q1
    _, q3 = prompts.physics_prompt("q3", object="rope")
    assert "Projective Dynamics or the Material Point Method" in q3 and "rope" in q3
    _, q5 = prompts.physics_prompt("q5", object="dough")
    assert "{jelly, metal, sand, foam, plasticine}" in q5 and "(Optional) Yield stress" in q5
    with pytest.raises(ConfigError, match="object name"):
        prompts.physics_prompt("q2")
    with pytest.raises(ConfigError, match="valid: q1"):
        prompts.physics_prompt("q6", object="x")


def test_a_missing_template_field_is_a_config_error():
    """render() refuses to leave a $field unfilled."""
    with pytest.raises(ConfigError, match="n_proposals"):
        prompts.render("sample")


def test_every_prompt_is_package_data():
    """All role prompts and their user templates load through importlib.resources."""
    names = set(prompts.available())
    for role in prompts.PROMPT_NAMES:
        assert {role, f"{role}_user"} <= names
    assert "physics" in names
