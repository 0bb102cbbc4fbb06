"""The simpact side of a bridge: a server process in a benchmark's own venv, spoken to on the wire (``wire.py``).

The server's stderr is kept as a log so that a crash names its cause. Ops every benchmark server offers:
``hello``, ``reset``, ``observe``, ``objects`` (ground truth), ``execute``, ``verdict``, ``close``.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import threading
import weakref
from collections import deque
from collections.abc import Sequence
from typing import Any

from simpact.core import stop
from simpact.errors import SimulationError
from simpact.worlds.bridge import venvs
from simpact.worlds.bridge.wire import PROTOCOL_VERSION, decode

_LIVE: weakref.WeakSet[BridgeClient] = weakref.WeakSet()


@stop.on_stop
def kill_servers() -> None:
    """Kill every bridge server this process started (a stopped run does not wait for a busy benchmark)."""
    for client in list(_LIVE):
        client.kill()


class BridgeClient:
    """One server process. ``call(op, **fields)`` returns the decoded reply or raises SimulationError."""

    def __init__(
        self,
        benchmark: str,
        *,
        args: Sequence[str] = (),
        env_vars: dict[str, str] | None = None,
        timeout_s: float = 600.0,
    ):
        exe = venvs.python(benchmark)
        self.benchmark = benchmark
        self.timeout_s = timeout_s
        self._stderr_tail: deque[str] = deque(maxlen=60)
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        if venvs.env(benchmark).vulkan:  # a CPU Vulkan driver for SAPIEN's renderer (lavapipe's env.sh)
            env.update(venvs.vulkan_env(env))
        env.update(env_vars or {})
        self._proc = subprocess.Popen(
            [str(exe), "-u", str(venvs.server_path(benchmark)), *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tempfile.gettempdir(),
        )
        _LIVE.add(self)
        self._reader = threading.Thread(target=self._drain_stderr, daemon=True)
        self._reader.start()
        self._lock = threading.Lock()
        hello = self.call("hello")
        if hello.get("protocol") != PROTOCOL_VERSION:
            raise SimulationError(
                f"the {benchmark} bridge speaks protocol {hello.get('protocol')}, simpact "
                f"{PROTOCOL_VERSION}: reinstall with `simpact worlds install {benchmark}`"
            )
        self.info = hello

    def _drain_stderr(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            self._stderr_tail.append(line.rstrip())

    def log_tail(self, n: int = 15) -> str:
        return "\n".join(list(self._stderr_tail)[-n:])

    def call(self, op: str, **fields: Any) -> dict:
        with self._lock:
            if self._proc.poll() is not None:
                raise SimulationError(
                    f"the {self.benchmark} bridge has exited (code {self._proc.returncode}):\n{self.log_tail()}"
                )
            assert self._proc.stdin is not None and self._proc.stdout is not None
            try:
                self._proc.stdin.write(json.dumps({"op": op, **fields}) + "\n")
                self._proc.stdin.flush()
            except BrokenPipeError as exc:
                raise SimulationError(f"the {self.benchmark} bridge closed its input:\n{self.log_tail()}") from exc
            line = _readline(self._proc, self.timeout_s)
            if not line:
                self._proc.wait(timeout=5)
                raise SimulationError(
                    f"the {self.benchmark} bridge died during {op!r} (code {self._proc.returncode}):\n{self.log_tail()}"
                )
        reply = json.loads(line)
        if not reply.get("ok"):
            raise SimulationError(f"{self.benchmark} bridge, {op}: {reply.get('error')}")
        return decode(reply)

    def kill(self) -> None:
        """Stop the server at once, whatever it is doing."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait(timeout=10)

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self.call("close")
            except SimulationError:
                pass
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
        for f in (self._proc.stdin, self._proc.stdout):
            if f is not None:
                f.close()


def _readline(proc: subprocess.Popen, timeout_s: float) -> str:
    out: list[str] = []

    def read():
        assert proc.stdout is not None
        out.append(proc.stdout.readline())

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        proc.kill()
        raise SimulationError(f"the bridge did not answer within {timeout_s:.0f} s and was stopped")
    return out[0]
