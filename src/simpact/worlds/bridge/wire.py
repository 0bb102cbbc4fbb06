"""The bridge's wire: JSON lines over a server process's stdin and stdout, arrays as ``.npy`` in base64.

Each request is one JSON object on a line, ``{"op": NAME, ...}``; each reply one JSON object, ``{"ok": true, ...,
"server_s": seconds}`` or ``{"ok": false, "error": ..., "traceback": ...}``. Arrays travel as
``{"__npy__": base64}`` (an ``.npy`` file, never a pickle). A server writes nothing else to stdout.

numpy and the standard library only: a server runs by path in a benchmark's own venv, where simpact is not
installed, and loads this file by its path (``bridge/<benchmark>/server.py`` loads ``bridge/wire.py``), not by
putting ``bridge/`` on ``sys.path``, where the folder ``bridge/metaworld/`` would shadow the benchmark's own
package.
"""

from __future__ import annotations

import base64
import io
import json
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any, TextIO

import numpy as np

PROTOCOL_VERSION = 1

Op = Callable[[dict], dict]


def encode(a: np.ndarray) -> dict:
    """An array as ``{"__npy__": base64 .npy}``."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return {"__npy__": base64.b64encode(buf.getvalue()).decode("ascii")}


def decode(value: Any) -> Any:
    """``value`` with every ``{"__npy__": ...}`` leaf turned back into an array."""
    if isinstance(value, dict):
        if set(value) == {"__npy__"}:
            return np.load(io.BytesIO(base64.b64decode(value["__npy__"])), allow_pickle=False)
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [decode(v) for v in value]
    return value


def protocol_stdout() -> TextIO:
    """A private copy of fd 1 for the protocol; fd 1 itself (C libraries' prints, a Vulkan loader's messages) and
    Python's ``sys.stdout`` go to stderr from here on. Call it first, before the benchmark is imported."""
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return out


def handle(ops: Mapping[str, Op], line: str) -> tuple[dict, str]:
    """The reply to one request line, and its op ("" when the line is not a request). Only the names in ``ops``
    can be called: a server's helpers are never reachable over the wire. A bad request is a reply, never the
    end of the server."""
    op = ""
    try:
        req = json.loads(line)
        if not isinstance(req, dict):
            raise ValueError(f"a request is a JSON object, got {type(req).__name__}")
        op = str(req.get("op", ""))
        if op not in ops:
            raise ValueError(f"unknown op {op!r}; ops: {', '.join(sorted(ops))}")
        t0 = time.perf_counter()
        return {"ok": True, **ops[op](req), "server_s": time.perf_counter() - t0}, op
    except Exception as exc:  # noqa: BLE001 - every failure of a request is reported to the client
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}, op


def watch_parent(period_s: float = 1.0) -> None:
    """End this process once its parent (the simpact process that started it) has gone, however it went."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="bridge-watch-parent", daemon=True).start()


def serve(ops: Mapping[str, Op], out: TextIO, lines: Any = None) -> None:
    """Answer requests from ``lines`` (default stdin) on ``out`` until ``close`` or the end of input, and
    exit if the parent process dies meanwhile (a busy server would not see its stdin close)."""
    if lines is None:
        watch_parent()
    for line in lines if lines is not None else sys.stdin:
        if not line.strip():
            continue
        reply, op = handle(ops, line)
        out.write(json.dumps(reply) + "\n")
        out.flush()
        if op == "close":
            break
