"""The benchmark bridge: a server in another interpreter answered in JSON lines, arrays intact, errors and crashes
reported with the server's own words, and a benchmark that is not installed names its install command."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from simpact.errors import MissingDependencyError, SimulationError
from simpact.worlds.bridge import client as bridge_client
from simpact.worlds.bridge import venvs

# A server that speaks protocol 1 with numpy only, like the real ones.
FAKE_SERVER = textwrap.dedent('''
    import base64, io, json, sys
    import numpy as np
    out = sys.stdout
    sys.stdout = sys.stderr
    print("a library that prints to stdout does not break the protocol")
    def enc(a):
        b = io.BytesIO(); np.save(b, a, allow_pickle=False)
        return {"__npy__": base64.b64encode(b.getvalue()).decode()}
    for line in sys.stdin:
        req = json.loads(line)
        op = req["op"]
        if op == "hello":
            rep = {"ok": True, "protocol": 1, "benchmark": "fake"}
        elif op == "image":
            rep = {"ok": True, "rgb": enc(np.arange(24, dtype=np.uint8).reshape(2, 4, 3)),
                   "nested": [{"d": enc(np.full((2, 2), 0.5, np.float32))}]}
        elif op == "die":
            sys.stderr.write("segfault in the physics engine\\n"); sys.stderr.flush(); sys.exit(3)
        elif op == "close":
            out.write(json.dumps({"ok": True}) + "\\n"); out.flush(); break
        else:
            rep = {"ok": False, "error": f"ValueError: unknown op {op!r}"}
        out.write(json.dumps(rep) + "\\n"); out.flush()
''')


@pytest.fixture
def fake(tmp_path, monkeypatch):
    server = tmp_path / "fake_server.py"
    server.write_text(FAKE_SERVER)
    monkeypatch.setattr(venvs, "python", lambda name: sys.executable)
    monkeypatch.setattr(venvs, "server_path", lambda name: server)
    c = bridge_client.BridgeClient("metaworld", timeout_s=30)
    yield c
    c.close()


def test_arrays_come_back_with_their_dtype_shape_and_values(fake):
    r = fake.call("image")
    assert r["rgb"].dtype == np.uint8 and r["rgb"].shape == (2, 4, 3)
    np.testing.assert_array_equal(r["rgb"].ravel(), np.arange(24))
    assert r["nested"][0]["d"].dtype == np.float32 and float(r["nested"][0]["d"][1, 1]) == 0.5


def test_a_server_error_is_a_simulation_error_with_the_servers_message(fake):
    with pytest.raises(SimulationError, match="unknown op 'fly'"):
        fake.call("fly")
    assert fake.call("image")["rgb"].shape == (2, 4, 3)  # the server lives on


def test_a_server_that_dies_is_reported_with_its_last_words(fake):
    with pytest.raises(SimulationError, match="segfault in the physics engine"):
        fake.call("die")
    with pytest.raises(SimulationError, match="has exited"):
        fake.call("image")


def test_a_benchmark_that_is_not_installed_names_its_install_command(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMPACT_VENVS", str(tmp_path / "none"))
    with pytest.raises(MissingDependencyError, match="simpact worlds install metaworld"):
        venvs.python("metaworld")
    from simpact.worlds import registry

    with pytest.raises(MissingDependencyError, match="simpact worlds install metaworld"):
        registry.make("metaworld:push", seed=0)
