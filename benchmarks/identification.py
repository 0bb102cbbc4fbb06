"""`simpact demo` with and without identification from the executed attempt (``ReplanConfig.identify``) on the
seeds where the first attempt failed.

Usage:
    python benchmarks/identification.py --from-results BENCH/results.jsonl [--limit 8] [--vlm offline]
    python benchmarks/identification.py --cases non_toppling_push:108,bowl_stacking:105

``--from-results`` takes the (task, seed) pairs of a ``simpact bench`` whose method ``simpact`` needed more than one
attempt (the first attempt was judged not done), the first ``--limit`` of them in file order. Each case runs the
demo's loop twice on the lab world (3 attempts, the default planner), once as the paper does (re-perception only)
and once with identification. Prints one row per case, then one JSON object of figures as the last line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def cases_from_results(path: str | Path, limit: int) -> list[tuple[str, int]]:
    out: list[tuple[str, int]] = []
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        r = json.loads(line)
        if r.get("method") == "simpact" and int(r.get("attempts") or 0) > 1 and (r["task"], int(r["seed"])) not in out:
            out.append((r["task"], int(r["seed"])))
    return out[:limit]


def parse_cases(spec: str) -> list[tuple[str, int]]:
    out = []
    for item in spec.split(","):
        task, _, seed = item.strip().partition(":")
        out.append((task, int(seed)))
    return out


def run_case(task: str, seed: int, identify: bool, vlm: str, attempts: int, out_dir: Path) -> dict:
    from simpact.planning.config import PlannerConfig
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.vlm.registry import get
    from simpact.worlds import registry

    t = time.perf_counter()
    world = registry.make(task, seed=seed)
    try:
        s = demo_summary(
            plan_and_execute(
                world,
                get(vlm),
                ReplanConfig(max_attempts=attempts, planner=PlannerConfig(), identify=identify),
                run_dir=out_dir,
            )
        )
    except Exception as exc:  # noqa: BLE001 - a failed run is a row, not the end of the benchmark
        s = {"success": False, "attempts": 0, "error": f"{type(exc).__name__}: {exc}"[:120], "seconds": {}}
    finally:
        world.close()
    s["wall_s"] = time.perf_counter() - t
    return s


def _fits(s: dict) -> str:
    fits = []
    for a in s.get("identification") or []:
        if a is None:
            continue
        if not a["disagrees"]:
            fits.append("agree")
        elif not a["fitted"]:
            fits.append(f"kept({a['score_before']}->{a['score_after'] if a['score_after'] is not None else '-'})")
        else:
            fits.extend(f"{o}.{p}={v:.3g}" for o, ps in a["fitted"].items() for p, v in ps.items())
    return " ".join(fits) or "-"


def main() -> None:
    from simpact.bench import print_figures, print_table

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-results", help="a bench's results.jsonl: the simpact trials with more than one attempt")
    src.add_argument("--cases", help="TASK:SEED,...")
    ap.add_argument("--limit", type=int, default=8, help="cases at most (--from-results)")
    ap.add_argument("--vlm", default="offline")
    ap.add_argument("--attempts", type=int, default=3)
    ap.add_argument("--out", default=None, help="keep the run directories here (default: a temporary folder)")
    a = ap.parse_args()
    cases = cases_from_results(a.from_results, a.limit) if a.from_results else parse_cases(a.cases)
    rows, records = [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(a.out) if a.out else Path(tmp)
        for task, seed in cases:
            base = run_case(task, seed, False, a.vlm, a.attempts, root / f"{task}_{seed}" / "without")
            ident = run_case(task, seed, True, a.vlm, a.attempts, root / f"{task}_{seed}" / "with")
            n_id = [x for x in ident.get("identification") or [] if x is not None]
            rec = {
                "task": task,
                "seed": seed,
                "without": {
                    "success": bool(base["success"]),
                    "attempts": base["attempts"],
                    "wall_s": round(base["wall_s"], 1),
                    "error": base.get("error"),
                },
                "with": {
                    "success": bool(ident["success"]),
                    "attempts": ident["attempts"],
                    "wall_s": round(ident["wall_s"], 1),
                    "error": ident.get("error"),
                    "identification_s": round(ident["seconds"].get("identification", 0.0), 2),
                    "compared": len(n_id),
                    "disagreed": sum(x["disagrees"] for x in n_id),
                    "fitted": sum(bool(x["fitted"]) for x in n_id),
                    "fits": _fits(ident),
                    "summaries": n_id,
                },
            }
            records.append(rec)
            w, i = rec["without"], rec["with"]
            rows.append(
                [
                    task,
                    seed,
                    w["success"],
                    w["attempts"],
                    w["wall_s"],
                    i["success"],
                    i["attempts"],
                    i["wall_s"],
                    i["identification_s"],
                    f"{i['disagreed']}/{i['compared']}",
                    i["fits"],
                    (w["error"] or i["error"] or "")[:40],
                ]
            )
            print(json.dumps(rec), flush=True)
    print_table(
        [
            "task",
            "seed",
            "ok w/o",
            "att w/o",
            "s w/o",
            "ok with",
            "att with",
            "s with",
            "ident s",
            "disagreed",
            "fitted",
            "error",
        ],
        rows,
        title="demo without / with identification",
    )
    n = len(records)
    print_figures(
        {
            "benchmark": "identification",
            "vlm": a.vlm,
            "cases": n,
            "cases_list": [f"{r['task']}:{r['seed']}" for r in records],
            "success_without": sum(r["without"]["success"] for r in records),
            "success_with": sum(r["with"]["success"] for r in records),
            "mean_attempts_without": round(sum(r["without"]["attempts"] for r in records) / max(n, 1), 2),
            "mean_attempts_with": round(sum(r["with"]["attempts"] for r in records) / max(n, 1), 2),
            "identifications": sum(r["with"]["compared"] for r in records),
            "disagreements": sum(r["with"]["disagreed"] for r in records),
            "fits": sum(r["with"]["fitted"] for r in records),
            "mean_identification_s": round(sum(r["with"]["identification_s"] for r in records) / max(n, 1), 2),
            "mean_wall_s_without": round(sum(r["without"]["wall_s"] for r in records) / max(n, 1), 1),
            "mean_wall_s_with": round(sum(r["with"]["wall_s"] for r in records) / max(n, 1), 1),
        }
    )


if __name__ == "__main__":
    main()
