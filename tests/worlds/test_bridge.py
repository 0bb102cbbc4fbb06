"""The benchmark bridge: a server in another interpreter answered in JSON lines, arrays intact, errors and crashes
reported with the server's own words, and a benchmark that is not installed names its install command."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from simpact.errors import MissingDependencyError, SimulationError
from simpact.worlds.bridge import client as bridge_client
from simpact.worlds.bridge import venvs, wire

BRIDGE = Path(venvs.__file__).parent
SERVERS = {name: BRIDGE / spec.server for name, spec in venvs.ENVS.items()}
BENCHMARK_OPS = {"hello", "reset", "observe", "objects", "execute", "verdict", "close"}

# A server on the real wire (loaded by path, as the benchmark servers load it), numpy only.
FAKE_SERVER = textwrap.dedent(f"""
    import importlib.util, sys
    import numpy as np
    spec = importlib.util.spec_from_file_location("wire", {str(BRIDGE / "wire.py")!r})
    wire = importlib.util.module_from_spec(spec); spec.loader.exec_module(wire)
    out = wire.protocol_stdout()
    print("a library that prints to stdout does not break the protocol")
    def die(req):
        sys.stderr.write("segfault in the physics engine\\n"); sys.stderr.flush(); sys.exit(3)
    wire.serve({{"hello": lambda r: {{"protocol": 1, "benchmark": "fake"}},
                "image": lambda r: {{"rgb": wire.encode(np.arange(24, dtype=np.uint8).reshape(2, 4, 3)),
                                     "nested": [{{"d": wire.encode(np.full((2, 2), 0.5, np.float32))}}]}},
                "die": die, "close": lambda r: {{}}}}, out)
""")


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


def test_a_bad_request_line_is_answered_and_only_the_listed_ops_are_reachable():
    """The wire answers a line that is not JSON (no op yet) and an op outside its table with an error reply."""
    ops = {"hello": lambda r: {"protocol": 1}, "close": lambda r: {}}
    reply, op = wire.handle(ops, "not json at all")
    assert reply["ok"] is False and op == "" and "JSONDecodeError" in reply["error"]
    reply, _ = wire.handle(ops, json.dumps({"op": "width_m"}))
    assert reply["ok"] is False and "unknown op 'width_m'" in reply["error"]
    assert wire.handle(ops, json.dumps({"op": "hello"}))[0]["protocol"] == 1


@pytest.mark.parametrize("name", ["metaworld", "maniskill"])
def test_a_benchmark_server_survives_a_bad_first_line_and_refuses_its_helpers(name):
    """The real server file, run by path before its benchmark is imported: a garbage first line, then a helper's
    name, are error replies; close ends it cleanly."""
    lines = (
        "garbage\n"
        + json.dumps({"op": "width_m"})
        + "\n"
        + json.dumps({"op": "close_env"})
        + "\n"
        + json.dumps({"op": "close"})
        + "\n"
    )
    r = subprocess.run(
        [sys.executable, str(SERVERS[name])],
        input=lines,
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "", "MUJOCO_GL": "egl"},
    )
    replies = [json.loads(line) for line in r.stdout.splitlines()]
    assert r.returncode == 0, r.stderr[-2000:]
    assert [x["ok"] for x in replies[:3]] == [False, False, False] and "unknown op 'width_m'" in replies[1]["error"]
    assert len(replies) == 4


@pytest.mark.parametrize("name", sorted(SERVERS))
def test_every_server_dispatches_from_an_explicit_table_on_the_one_wire(name):
    """No server dispatches by getattr over its own methods, and each loads bridge/wire.py."""
    src = SERVERS[name].read_text()
    assert '"wire.py"' in src and "wire.serve(" in src and "getattr(server, op" not in src
    tree = ast.parse(src)
    ops_fn = next((n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "ops"), None)
    if ops_fn is not None:  # a benchmark server: its table holds the protocol's ops, nothing else
        names = {c.value for c in ast.walk(ops_fn) if isinstance(c, ast.Constant) and isinstance(c.value, str)}
        names -= {"The operations a client may call: the protocol's, never a helper."}
        assert BENCHMARK_OPS <= names and not names & {"close_env", "width_m", "verdict_fast", "serve"}


FAKE_METAWORLD = textwrap.dedent(f"""
    import importlib.util
    import numpy as np
    spec = importlib.util.spec_from_file_location("wire", {str(BRIDGE / "wire.py")!r})
    wire = importlib.util.module_from_spec(spec); spec.loader.exec_module(wire)
    out = wire.protocol_stdout()
    obj = {{"name": "obj", "fixed": False, "shape": "cylinder", "position_m": [0.0, 0.6, 0.02],
            "quat_wxyz": [1, 0, 0, 0], "size_m": [0.04, 0.04, 0.04], "rgba": [1, 0, 0, 1]}}
    verdict = {{"success": True, "metrics": {{"obj_to_target": 0.01, "steps": 10}}}}
    wire.serve({{
        "hello": lambda r: {{"protocol": 1}},
        "reset": lambda r: {{"goal_m": [0.0, 0.7, 0.02], "objects": [obj], "dt_s": 0.02,
                             "tcp_to_mocap_m": [0.0, 0.0, 0.0],
                             "workspace": {{"low": [-0.5, 0.4, 0.05], "high": [0.5, 1.0, 0.3]}}}},
        "execute": lambda r: {{"failure": None, "steps": 10, "contacts": {{}}, **verdict}},
        "observe": lambda r: {{"rgb": wire.encode(np.zeros((4, 4, 3), np.uint8)),
                               "depth_m": wire.encode(np.ones((4, 4), np.float32)),
                               "K": [[4, 0, 2], [0, 4, 2], [0, 0, 1]], "T_world_cam": np.eye(4).tolist(),
                               "camera": "c", "tcp_m": [0.0, 0.6, 0.2], "tcp_quat_wxyz": [0, 1, 0, 0],
                               "width_m": 0.05, "steps": 0}},
        "verdict": lambda r: verdict, "close": lambda r: {{}}}}, out)
""")


def test_a_bridge_worlds_execution_time_is_the_servers_steps_times_its_own_step(tmp_path, monkeypatch):
    """sim_time_s = steps x the dt_s the server reported at reset (not a constant of the client's)."""
    from simpact.core.types import Pose, Waypoint
    from simpact.worlds.bridge.metaworld.world import MetaWorldWorld

    server = tmp_path / "mw.py"
    server.write_text(FAKE_METAWORLD)
    monkeypatch.setattr(venvs, "python", lambda name: sys.executable)
    monkeypatch.setattr(venvs, "server_path", lambda name: server)
    with MetaWorldWorld("push", seed=3) as world:
        assert world.dt_s == 0.02 and "Push the red puck 10 cm forward" in world.instruction
        ex = world.execute(
            [
                Waypoint(
                    pose=Pose(position=(0.0, 0.6, 0.2), quat_wxyz=(0, 1, 0, 0)), gripper_width_m=0.05, duration_s=1.0
                )
            ]
        )
        assert ex.ok and ex.verdict.success and ex.sim_time_s == pytest.approx(10 * 0.02)


@pytest.mark.parametrize("name", sorted(venvs.ENVS))
def test_every_benchmark_venv_installs_from_a_committed_lock(name, tmp_path, monkeypatch):
    """Each env has its lock (pinning its own packages), and install passes it to pip as constraints."""
    lock = venvs.lock_file(name)
    assert lock is not None, f"no lock for {name}: python3 scripts/lock.py --world {name}"

    def norm(req: str) -> str:
        return re.sub(r"[-_.]+", "-", req.split("==")[0]).lower()

    pins = {norm(line) for line in lock.read_text().splitlines() if "==" in line and not line.startswith("#")}
    assert {norm(p) for p in venvs.env(name).packages} <= pins
    calls = []

    def fake_run(cmd, **kw):
        calls.append(cmd)
        if cmd[1:3] == ["-m", "venv"]:
            (Path(cmd[3]) / "bin").mkdir(parents=True)
            (Path(cmd[3]) / "bin" / "python").write_text("")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setenv("SIMPACT_VENVS", str(tmp_path))
    monkeypatch.setattr(venvs.subprocess, "run", fake_run)
    monkeypatch.setattr(venvs, "vulkan_env_file", lambda: tmp_path)  # exists: no lavapipe install
    venvs.install(name)
    pip = next(c for c in calls if "pip" in c)
    assert pip[pip.index("-c") + 1] == str(lock)
