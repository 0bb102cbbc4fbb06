"""The VLM layer: backends behind one protocol, a registry, one failure policy, wire schemas and prompts.

Typical use::

    from simpact import vlm
    backend = vlm.get("gemini:gemini-3.8-flash", timeout_s=60)    # or vlm.default_backend() ("offline")
    reply = vlm.complete_validated(backend, request, validate=vlm.action_validator("sample"))
    proposals = vlm.to_proposal_set(reply.parsed)

Importing this package imports no SDK; a backend imports its SDK when it is built.
"""

from simpact.vlm.cache import CachedBackend, request_key
from simpact.vlm.options import DEFAULT_MODELS, BackendOptions, default_model
from simpact.vlm.policy import Failure, RetryPolicy, classify, complete_validated
from simpact.vlm.protocol import Role, VLMBackend, VLMReply, VLMRequest
from simpact.vlm.registry import DEFAULT_BACKEND, default_backend, get, names, parse_spec, register
from simpact.vlm.schemas import (
    PHYSICS_SCHEMAS,
    ROLE_SCHEMAS,
    action_validator,
    select_validator,
    strict_json_schema,
    to_proposal_set,
)

__all__ = [
    "DEFAULT_BACKEND",
    "DEFAULT_MODELS",
    "PHYSICS_SCHEMAS",
    "ROLE_SCHEMAS",
    "BackendOptions",
    "CachedBackend",
    "Failure",
    "RetryPolicy",
    "Role",
    "VLMBackend",
    "VLMReply",
    "VLMRequest",
    "action_validator",
    "classify",
    "complete_validated",
    "default_backend",
    "default_model",
    "get",
    "names",
    "parse_spec",
    "register",
    "request_key",
    "select_validator",
    "strict_json_schema",
    "to_proposal_set",
]
