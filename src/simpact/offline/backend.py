"""The ``offline`` backend: a deterministic, documented stand-in so that simpact runs end to end with no key.

It is NOT a VLM and never claims to be: every reply's reasoning starts with "[offline heuristic, not a VLM]". It reads
only ``request.context``, the structured twin of the prompt (the very JSON the prompt shows; never the images): it
proposes parameterized primitive sequences for the instruction patterns of the seven lab tasks, improves the best
rollouts by local search, and judges rollouts with gates measured on the simulated final state. Any other instruction
raises a ``SimpactError`` saying that a VLM backend is needed. See docs/offline_backend.md. It lives in its own package,
above ``simpact.vlm``, and registers through the same entry-point group as every other backend.
"""

from __future__ import annotations

import json
import time
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from simpact.errors import SimpactError, VLMError
from simpact.offline import answers, locate
from simpact.offline.plan import SceneView
from simpact.offline.strategies import Judgement, OfflineTask, match_task, read_params
from simpact.vlm.protocol import VLMReply, VLMRequest

TAG = "[offline heuristic, not a VLM]"


def _rng(*keys: Any) -> np.random.Generator:
    """A generator seeded by the given keys only (stable across processes, unlike hash())."""
    return np.random.default_rng([zlib.crc32(json.dumps(k, sort_keys=True, default=str).encode()) for k in keys])


class OfflineBackend:
    name = "offline"

    def __init__(self, model: str = "offline-heuristic-v1"):
        if model not in ("", "offline-heuristic-v1"):
            raise SimpactError(f"the offline backend has one model, 'offline-heuristic-v1', not {model!r}")
        self.model = "offline-heuristic-v1"

    def __repr__(self) -> str:
        return "OfflineBackend(deterministic heuristic stand-in, not a VLM)"

    def complete(self, request: VLMRequest) -> VLMReply:
        t0 = time.perf_counter()
        ctx = request.context or {}
        handler = getattr(self, f"_{request.role}", None)
        if handler is None:
            raise SimpactError(f"the offline backend has no answer for role {request.role!r}")
        data = handler(ctx)
        text = json.dumps(data)
        parsed = None
        if request.schema is not None:
            try:
                parsed = request.schema.model_validate(_fit(data, request.schema))
            except ValidationError as exc:  # a schema the stand-in was not written for
                raise VLMError(
                    f"the offline backend's {request.role} answer does not fit {request.schema.__name__}: {exc}",
                    raw_text=text,
                ) from exc
        return VLMReply(text=text, parsed=parsed, model=self.model, latency_s=time.perf_counter() - t0)

    # ---- roles --------------------------------------------------------------------------------------------
    def _sample(self, ctx: Mapping[str, Any]) -> dict:
        instr = ctx.get("instruction", "")
        task = match_task(instr)
        view = SceneView(ctx.get("scene"))
        n = int(ctx.get("n_proposals", 5))
        rng = _rng("sample", ctx.get("seed", 0), ctx.get("call_index", 0))
        props = [p.proposal("sample") for p in task.sample(view, instr, rng, n)]
        for p in props:
            p["description"] = f"{TAG} {task.name}: {p['description']}"
        return {"action_proposals": props}

    def _judgement(self, ctx: Mapping[str, Any], entry: Mapping[str, Any]) -> tuple[OfflineTask, Judgement]:
        instr = ctx.get("instruction", "")
        task = match_task(instr)
        view = SceneView(ctx.get("scene"))
        if entry.get("error"):
            return task, Judgement(False, f"not simulated: {entry['error']}", 0.0)
        c = entry.get("context") or {}
        if c.get("ok") is False:
            return task, Judgement(False, f"the simulation diverged: {c.get('failure')}", 0.0)
        return task, task.judge(view, instr, entry)

    def _judge(self, ctx: Mapping[str, Any]) -> dict:
        """Only what the judge prompt carries: the scene before the actions and the outcome (initial and final
        snapshots, contacts; ``simpact.vlm.prompts.judge_outcome``)."""
        out = ctx.get("outcome")
        if not isinstance(out, Mapping) or "final" not in out:
            raise SimpactError(
                "the judge role needs context['outcome'] = {'initial', 'final', 'contacts'} "
                "(simpact.vlm.prompts.judge_outcome), as the judge prompt shows it"
            )
        entry = {
            "initial": out.get("initial") or {},
            "source": out.get("source", "simulation"),
            "error": None,
            "context": {"snapshots": [out["final"]], "contacts": out.get("contacts") or {}},
        }
        _, j = self._judgement(ctx, entry)
        return {"reasoning": f"{TAG} {j.reasoning}", "success": bool(j.success), "score": round(float(j.score), 4)}

    def _select(self, ctx: Mapping[str, Any]) -> dict:
        rolls = list(ctx.get("rollouts") or [])
        if not rolls:
            raise SimpactError("the select role needs context['rollouts'] with at least one rollout")
        scored = [self._judgement(ctx, r)[1] for r in rolls]
        best = int(np.argmax([j.score for j in scored]))  # first of equals: deterministic
        return {
            "reasoning": f"{TAG} rollout {best} scores highest ({scored[best].score:.2f}): {scored[best].reasoning}",
            "best_index": best,
        }

    def _optimize(self, ctx: Mapping[str, Any]) -> dict:
        instr = ctx.get("instruction", "")
        task = match_task(instr)
        view = SceneView(ctx.get("scene"))
        rolls = list(ctx.get("rollouts") or [])
        rng = _rng("optimize", ctx.get("seed", 0), ctx.get("iteration", 0))
        scored = [(self._judgement(ctx, r)[1], r) for r in rolls]
        scored = [(j, r) for j, r in scored if read_params(r.get("proposal", {}).get("description", ""))]
        if not scored:
            plan = task.sample(view, instr, rng, 1)[0]
            why = "no earlier rollout carries offline parameters; a fresh sample"
        else:
            j, r = max(scored, key=lambda jr: jr[0].score)
            base = read_params(r["proposal"]["description"])
            new = task.correct(view, instr, dict(base), j)
            # A little deterministic exploration so that repeated iterations on the same best do not repeat.
            new = task.clip({k: v * (1.0 + 0.03 * float(rng.standard_normal())) for k, v in new.items()})
            plan = task._plan(view, instr, new)
            why = f"best rollout {r.get('index')} (score {j.score:.2f}): {j.reasoning}; adjusted accordingly"
        prop = plan.proposal("optimize")
        prop["description"] = f"{TAG} {task.name}: {why}. {prop['description']}"
        return {"action_proposals": [prop]}

    def _verify(self, ctx: Mapping[str, Any]) -> dict:
        instr = ctx.get("instruction", "")
        task = match_task(instr)
        view = SceneView(ctx.get("scene"))
        params = read_params((ctx.get("proposal") or {}).get("description", ""))
        if not params:
            return {
                "reasoning": f"{TAG} the proposal carries no parameters the heuristic can check",
                "success": False,
                "score": 0.0,
            }
        j = task.verify(view, instr, params)
        return {"reasoning": f"{TAG} {j.reasoning}", "success": bool(j.success), "score": round(float(j.score), 4)}

    def _objects(self, ctx: Mapping[str, Any]) -> dict:
        out = []
        for q in answers.objects_answer(ctx.get("instruction", "")):
            shape = q["shape"] or ("other" if q["kind"] == "rigid" else None)
            out.append(
                {
                    **q,
                    "simulator": q["kind"],
                    "wire_shape": {"open_box": "box", "mesh": "other", None: "other"}.get(shape, shape),
                    "colors": [w for w in q["name"].split()[:-1]],
                }
            )
        return {"objects": out, "reasoning": f"{TAG} object phrases parsed from the instruction"}

    def _locate(self, ctx: Mapping[str, Any]) -> dict:
        return locate.locate_answer(ctx)

    def _support(self, ctx: Mapping[str, Any]) -> dict:
        ans = locate.support_answer(ctx)
        return {**ans, "reasoning": f"{TAG} {ans['reasoning']}"}

    def _physics(self, ctx: Mapping[str, Any]) -> dict:
        q = str(ctx.get("question", "")).upper()
        if q == "Q1":
            return self._objects(ctx)
        name = ctx.get("object_name") or ctx.get("object") or ""
        return {**answers.physics_answer(q, name), "reasoning": f"{TAG} table of common materials (offline.answers)"}


def _fit(data: Any, schema: type[BaseModel]) -> Any:
    """Keep only the fields ``schema`` declares (closed schemas forbid extras); map the objects' shape words."""
    if not isinstance(data, dict):
        return data
    fields = schema.model_fields
    out = {}
    for k, v in data.items():
        if k not in fields:
            continue
        sub = _item_model(fields[k].annotation)
        if sub is not None and isinstance(v, list):
            if "simulator" in sub.model_fields:
                v = [{**x, "shape": x.get("wire_shape")} for x in v]
            v = [_fit(x, sub) for x in v]
        out[k] = v
    return out


def _item_model(annotation: Any) -> type[BaseModel] | None:
    import typing

    for a in typing.get_args(annotation):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None
