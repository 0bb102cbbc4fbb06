"""Wall time of one plan against a slow VLM: concurrent calls versus one at a time, and versus the critical path.

A fake OpenAI-compatible server on 127.0.0.1 answers every call after a fixed latency (``--latency``, 2 s) with
valid answers chosen by the reply schema the request asks for; the real ``openai`` backend talks to it. One
``simpact plan`` (``plan()`` on the carton scene with the scene given, as ``simpact plan OBS --scene``; K = 10,
K_max = 13, the default 5 sampling calls of 2 proposals) runs:

- with the default concurrency (8) and with ``concurrency=1`` (the sequential schedule), at the latency;
- with the default concurrency at zero latency: the plan's own work (rollouts, rendering, HTTP), T0.

The critical path is T0 + rounds x latency, where the rounds are the calls that must wait for each other: one
sampling round, then the optimizer/judge chain (each optimizer call sees the verdicts before it). Two scenarios:
the judge accepts the first optimized plan (a chain of 2 calls), or no plan (the whole chain, 2 x (K_max - K)).
No schedule can beat calls / rounds on the time spent waiting for the VLM (7 / 3 and 11 / 7 here), and the
plan's own work T0 is in both runs: the wall-time speedup reaches 2 only while T0 is at most about one call's
latency. ``vlm_wait_speedup`` is the speedup with T0 taken out of both runs.

    python benchmarks/vlm_latency.py [--latency 2.0]

Prints a table, then, as its last line, one JSON object with the figures (seconds and ratios).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _push(i: int) -> dict[str, Any]:
    return {
        "description": f"low push {i}",
        "action_sequence": [
            {"type": "GRASP", "width": 0.0, "reasoning": "closed jaws push flat"},
            {"type": "DESCEND", "delta_z": 0.21, "reasoning": "push low, below the centre of mass"},
            {"type": "PUSH", "delta_x": 0.10 + 0.005 * (i % 10), "delta_y": 0.0, "reasoning": "forward"},
            {"type": "LIFT", "delta_z": 0.1, "reasoning": "clear the carton"},
        ],
    }


def _answer(body: dict[str, Any], state: dict[str, Any]) -> dict[str, Any]:
    schema = ((body.get("response_format") or {}).get("json_schema") or {}).get("name", "")
    text = next(p["text"] for p in body["messages"][-1]["content"] if p["type"] == "text")
    with state["lock"]:
        state["calls"] += 1
        n = state["calls"]
    if schema == "SampleProposalSetWire":
        k = int(re.search(r"Propose (\d+) different", text).group(1))
        return {"action_proposals": [_push(n * 2 + j) for j in range(k)]}
    if schema == "OptimizeProposalSetWire":
        return {
            "action_proposals": [
                {
                    "description": "optimized low push",
                    "action_sequence": [
                        {"type": "gripper_control", "width": 0.0, "reasoning": ""},
                        {"type": "move", "delta_z": -0.22, "reasoning": ""},
                        {"type": "move", "delta_x": 0.12 + 0.002 * (n % 10), "reasoning": ""},
                        {"type": "move", "delta_z": 0.1, "reasoning": ""},
                    ],
                }
            ]
        }
    if schema == "JudgeWire":
        return {"reasoning": "fake judge", "success": state["judge_success"], "score": 0.5}
    if schema == "CheckReply":  # `simpact vlm check` against this server
        return {"ok": True, "sum": 5}
    if schema == "SelectWire":
        return {"reasoning": "fake select", "best_index": 0}
    return {"reasoning": "fake verify", "success": True, "score": 0.5}


def serve(latency_s: float) -> tuple[ThreadingHTTPServer, dict[str, Any]]:
    """The fake server: ``state["latency_s"]`` and ``state["judge_success"]`` may be changed between runs."""
    state: dict[str, Any] = {
        "latency_s": latency_s,
        "judge_success": True,
        "calls": 0,
        "lock": threading.Lock(),
        "in_flight": 0,
        "max_in_flight": 0,
    }

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args: Any) -> None:
            pass

        def do_POST(self) -> None:
            body = json.loads(self.rfile.read(int(self.headers.get("content-length") or 0)))
            with state["lock"]:
                state["in_flight"] += 1
                state["max_in_flight"] = max(state["max_in_flight"], state["in_flight"])
            time.sleep(state["latency_s"])
            content = json.dumps(_answer(body, state))
            with state["lock"]:
                state["in_flight"] -= 1
            data = json.dumps(
                {
                    "id": "x",
                    "object": "chat.completion",
                    "created": 0,
                    "model": body["model"],
                    "choices": [
                        {"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}
                    ],
                    "usage": {"prompt_tokens": 1000, "completion_tokens": 100, "total_tokens": 1100},
                }
            ).encode()
            self.send_response(200)
            self.send_header("content-type", "application/json")
            self.send_header("content-length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    return httpd, state


def run_plan(
    url: str, state: dict[str, Any], obs, scene, *, latency_s: float, concurrency: int, judge_success: bool
) -> dict[str, Any]:
    from simpact.planning import PlannerConfig, plan
    from simpact.vlm import get

    state.update(latency_s=latency_s, judge_success=judge_success, max_in_flight=0)
    backend = get("openai:fake-vlm", base_url=url, timeout_s=60, max_retries=0)
    cfg = PlannerConfig(k=10, k_max=13, concurrency=concurrency)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        r = plan(obs, vlm=backend, config=cfg, scene=scene, run_dir=Path(d) / "run")
        wall = time.perf_counter() - t
    roles = r.vlm["by_stage"]
    n_opt = sum(1 for s in r.history if s.stage == "optimize")
    judged = sum(1 for s in r.history if s.verdict is not None and s.verdict.source == "judge")
    return {
        "wall_s": wall,
        "calls": r.vlm["calls"],
        "rounds": 1 + n_opt + judged,
        "success": r.success,
        "max_in_flight": state["max_in_flight"],
        "by_stage_calls": {k: v["calls"] for k, v in roles.items()},
    }


def main() -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--latency", type=float, default=2.0, help="seconds per call (default 2)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from planning.helpers import carton_scene, observation_of

    from simpact.bench import print_figures, print_table
    from simpact.planning.rollouts import shutdown_pools

    scene = carton_scene()
    obs = observation_of(scene)
    httpd, state = serve(args.latency)
    url = f"http://127.0.0.1:{httpd.server_address[1]}/v1"
    L = args.latency
    figures: dict[str, Any] = {"latency_s": L}
    rows = []
    try:
        run_plan(url, state, obs, scene, latency_s=0.0, concurrency=8, judge_success=True)  # warm the rollout pool
        for name, ok in (("first_optimized_accepted", True), ("nothing_accepted", False)):
            t0 = run_plan(url, state, obs, scene, latency_s=0.0, concurrency=8, judge_success=ok)
            conc = run_plan(url, state, obs, scene, latency_s=L, concurrency=8, judge_success=ok)
            seq = run_plan(url, state, obs, scene, latency_s=L, concurrency=1, judge_success=ok)
            critical = t0["wall_s"] + conc["rounds"] * L
            f = {
                "plan_work_s": t0["wall_s"],
                "calls": conc["calls"],
                "rounds": conc["rounds"],
                "concurrent_wall_s": conc["wall_s"],
                "sequential_wall_s": seq["wall_s"],
                "critical_path_s": critical,
                "sequential_schedule_s": t0["wall_s"] + conc["calls"] * L,
                "wall_over_critical_path": conc["wall_s"] / critical,
                "speedup_over_sequential": seq["wall_s"] / conc["wall_s"],
                # the time spent waiting for the VLM alone (the plan's own work T0 taken out of both runs), and
                # the most any schedule can gain on it: calls / rounds
                "vlm_wait_speedup": (seq["wall_s"] - t0["wall_s"]) / max(conc["wall_s"] - t0["wall_s"], 1e-9),
                "vlm_wait_speedup_bound": conc["calls"] / conc["rounds"],
                "max_calls_in_flight": conc["max_in_flight"],
                "sequential_max_in_flight": seq["max_in_flight"],
            }
            figures.update({f"{name}.{k}": v for k, v in f.items()})
            rows.append(
                [
                    name,
                    conc["calls"],
                    conc["rounds"],
                    f"{t0['wall_s']:.1f}",
                    f"{critical:.1f}",
                    f"{conc['wall_s']:.1f}",
                    f"{seq['wall_s']:.1f}",
                    f"{f['wall_over_critical_path']:.2f}",
                    f"{f['speedup_over_sequential']:.2f}",
                    f"{f['vlm_wait_speedup']:.2f}",
                    f"{f['vlm_wait_speedup_bound']:.2f}",
                    conc["max_in_flight"],
                ]
            )
    finally:
        httpd.shutdown()
        httpd.server_close()
        shutdown_pools()
    print_table(
        [
            "scenario",
            "calls",
            "rounds",
            "work s",
            "critical s",
            "concurrent s",
            "sequential s",
            "wall/critical",
            "speedup",
            "VLM-wait speedup",
            "bound",
            "in flight",
        ],
        rows,
        title=f"One plan, K=10, K_max=13, {L:g} s per VLM call (fake OpenAI-compatible server)",
    )
    a = "first_optimized_accepted"
    figures["acceptance"] = {
        "wall_at_most_1.3x_critical_path": figures[f"{a}.wall_over_critical_path"] <= 1.3,
        "at_least_2x_faster_than_sequential": figures[f"{a}.speedup_over_sequential"] >= 2.0,
    }
    out = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in figures.items()}
    print_figures(out)
    return out


if __name__ == "__main__":
    main()
