"""The offline stand-in's logic: instruction patterns, parameterized plans, measured gates.

Not a VLM. It reads only the structured request context (``docs/offline_backend.md``) so that simpact's whole
loop runs with no key and in CI; :class:`simpact.vlm.backends.offline.OfflineBackend` wires it to the protocol.
"""
