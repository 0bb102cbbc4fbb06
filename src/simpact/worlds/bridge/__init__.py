"""Bridges to benchmarks that pin their own MuJoCo or numpy: each runs in its own virtual environment as a small
server process (``NAME/server.py``) that simpact talks to over stdin/stdout on one wire (``wire``, ``client``);
``BridgeWorld`` is the World every benchmark subclasses; ``venvs`` installs them from their locks."""
