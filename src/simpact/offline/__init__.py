"""The offline stand-in: a deterministic, documented backend so that simpact's whole loop runs with no key.

Not a VLM. It answers each request from what a VLM would get (the request's text and the structured context
the planner really sends, which is the prompt's JSON): ``strategies/`` holds one parameterized strategy per
lab instruction pattern, ``gates`` every constant they use, ``answers`` the physics questions Q1-Q5, and
``backend`` wires them to the VLM protocol. It sits above ``simpact.vlm`` and imports nothing from perception,
planning or the lab. See docs/offline_backend.md.
"""
