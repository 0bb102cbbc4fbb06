"""A run stopped from outside ends cleanly: SIGTERM (a scheduler, a container) and Ctrl-C stop `simpact plan`,
kill the rollout workers and the waits it started, print one JSON error, exit 128 + the signal, and leave no
process of it behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from simpact.core import stop


def _group(pgid: int) -> list[str]:
    """The processes (pid and command) still in process group ``pgid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            cmd = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:120]
            out.append(f"{stat.parent.name}: {cmd}")
    return out


def _simpact(*args: str, cwd: Path) -> subprocess.Popen:
    exe = [sys.executable, "-m", "simpact.cli.main", *args]
    return subprocess.Popen(
        exe, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )  # its own process group: everything it starts is in it


def _wait_for(predicate, timeout_s: float) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def _stopped_cleanly(proc: subprocess.Popen, signum: int, code: int) -> dict:
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err[-3000:]
    assert _wait_for(lambda: not _group(proc.pid), 10.0), f"left behind: {_group(proc.pid)}"
    return json.loads(out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def bowl_obs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("obs")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "simpact.cli.main",
            "lab",
            "observe",
            "bowl_stacking",
            "--seed",
            "3",
            "--out",
            str(d / "obs"),
        ],
        check=True,
        capture_output=True,
    )
    return d / "obs"


def test_sigterm_during_rollouts_kills_the_workers_and_leaves_no_process(bowl_obs, tmp_path):
    """SIGTERM while two rollout workers run: exit 143 with one JSON error; the forkserver, the resource tracker
    and the workers are gone within 10 s."""
    run = tmp_path / "run"
    proc = _simpact(
        "plan", str(bowl_obs), "--vlm", "offline", "--workers", "2", "--out", str(run), "--json", cwd=tmp_path
    )
    started = _wait_for(lambda: any((run / "rollouts").glob("*")) if (run / "rollouts").exists() else False, 120.0)
    assert started, proc.communicate(timeout=5)
    assert len(_group(proc.pid)) >= 3  # the planner, the forkserver, workers: there is something to kill
    err = _stopped_cleanly(proc, signal.SIGTERM, 128 + signal.SIGTERM)
    assert err["ok"] is False and err["error"] == "Terminated" and "resume" in err["message"]


def test_ctrl_c_while_waiting_for_a_hand_written_reply_ends_the_run(bowl_obs, tmp_path):
    """SIGINT while the manual backend waits for reply.json (in a worker thread): exit 130 within seconds."""
    replies = tmp_path / "replies"
    proc = _simpact(
        "plan",
        str(bowl_obs),
        "--vlm",
        "manual",
        "--vlm-option",
        f"directory={replies}",
        "--out",
        str(tmp_path / "run"),
        "--json",
        cwd=tmp_path,
    )
    assert _wait_for(lambda: (replies / "req_0001" / "prompt.md").exists(), 60.0), proc.communicate(timeout=5)
    time.sleep(0.5)
    err = _stopped_cleanly(proc, signal.SIGINT, 130)
    assert err["error"] == "Interrupted"


def test_a_stop_request_ends_a_wait_at_once_and_runs_the_cleanups():
    """stop.sleep returns at once with Stopped after a request; a signal inside stoppable runs the cleanups."""
    ran = []
    stop.on_stop(cleanup := lambda: ran.append(1))
    try:
        with pytest.raises(stop.Terminated):
            with stop.stoppable():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
        assert ran == [1] and stop.requested()
        t0 = time.monotonic()
        with pytest.raises(stop.Stopped):
            stop.sleep(5)
        assert time.monotonic() - t0 < 0.5
    finally:
        stop.reset()
        stop._CLEANUPS.remove(cleanup)


def test_a_stopped_process_whose_exit_hangs_still_ends_with_the_signals_code():
    """The backstop: an exit held open by a thread that will not end (a pool's manager waiting on a worker
    started after the cleanups ran) is cut short with 128 + the signal's number."""
    code = (
        "import threading, time\n"
        "from simpact.core import stop\n"
        "threading.Thread(target=time.sleep, args=(120,)).start()\n"  # not a daemon: the exit waits for it
        "stop.exit_within(0.5, 143)\n"
    )
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 143, proc.stderr[-2000:]
    assert time.monotonic() - t0 < 30.0
