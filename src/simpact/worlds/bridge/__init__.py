"""Bridges to benchmarks that pin their own MuJoCo or numpy: each runs in its own virtual environment as a small
server process (``servers/``) that simpact talks to over stdin/stdout (``client``). ``venvs`` installs them."""
