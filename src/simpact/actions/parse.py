"""Parse VLM output into actions. Every failure is a typed ``ActionParseError`` that keeps the raw item."""

from __future__ import annotations

import json
import math
import re
from typing import Any

from pydantic import TypeAdapter, ValidationError

from simpact.actions.primitives import ACTION_TYPES, Action, ActionProposal, ProposalSet
from simpact.errors import ActionParseError

_ADAPTER: TypeAdapter = TypeAdapter(Action)
_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.S)


def extract_json(text: str) -> Any:
    """The first JSON value in ``text``: plain, inside a ``` fence, or embedded in prose."""
    if not isinstance(text, str):
        raise ActionParseError(f"expected text, got {type(text).__name__}", raw=text)
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    for c in candidates:
        try:
            return json.loads(c)
        except json.JSONDecodeError:
            pass
    # Embedded in prose: decode from the first brace or bracket.
    dec = json.JSONDecoder()
    for i, ch in enumerate(text):
        if ch in "{[":
            try:
                return dec.raw_decode(text[i:])[0]
            except json.JSONDecodeError:
                continue
    raise ActionParseError("the reply contains no complete JSON value (truncated or not JSON)", raw=text)


def parse_action(item: Any, index: int | None = None) -> Action:
    where = f"action {index}" if index is not None else "action"
    if not isinstance(item, dict):
        raise ActionParseError(f"{where} must be a JSON object, got {type(item).__name__}", raw=item, index=index)
    t = item.get("type")
    if not isinstance(t, str):
        raise ActionParseError(
            f"{where} has no string 'type'; valid types: {sorted(ACTION_TYPES)}", raw=item, index=index
        )
    key = t.strip()
    if key not in ACTION_TYPES:  # tolerate case: "push", "Gripper_Control"
        matches = [k for k in ACTION_TYPES if k.lower() == key.lower()]
        if not matches:
            raise ActionParseError(
                f"{where} has unknown type {t!r}; valid types: {sorted(ACTION_TYPES)}", raw=item, index=index
            )
        key = matches[0]
    for k, v in item.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ActionParseError(f"{where} ({key}): field '{k}' is not finite ({v})", raw=item, index=index)
    try:
        return _ADAPTER.validate_python({**item, "type": key})
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or 'item'}: {e['msg']}" for e in exc.errors())
        raise ActionParseError(f"{where} ({key}) is invalid: {problems}", raw=item, index=index) from exc


def parse_sequence(items: Any) -> tuple[Action, ...]:
    if not isinstance(items, list):
        raise ActionParseError(f"action_sequence must be a list, got {type(items).__name__}", raw=items)
    if not items:
        raise ActionParseError("action_sequence is empty", raw=items)
    return tuple(parse_action(it, i) for i, it in enumerate(items))


def parse_proposals(data: Any) -> ProposalSet:
    """Parse ``{"action_proposals": [...]}`` (or its JSON text). A bare list of actions is one proposal."""
    if isinstance(data, str):
        data = extract_json(data)
    if isinstance(data, list) and data and isinstance(data[0], dict) and "type" in data[0]:
        data = {"action_proposals": [{"description": "", "action_sequence": data}]}
    if not isinstance(data, dict):
        raise ActionParseError(f"expected a JSON object with 'action_proposals', got {type(data).__name__}", raw=data)
    props = data.get("action_proposals")
    if props is None and "action_sequence" in data:
        props = [data]
    if not isinstance(props, list) or not props:
        raise ActionParseError("'action_proposals' must be a non-empty list", raw=data)
    out = []
    for i, p in enumerate(props):
        if not isinstance(p, dict):
            raise ActionParseError(f"proposal {i} must be an object", raw=p, index=i)
        try:
            seq = parse_sequence(p.get("action_sequence"))
        except ActionParseError as exc:
            raise ActionParseError(f"proposal {i}: {exc}", raw=exc.raw, index=exc.index) from exc
        desc = p.get("description", "")
        out.append(ActionProposal(description=desc if isinstance(desc, str) else str(desc), action_sequence=seq))
    return ProposalSet(action_proposals=tuple(out))
