"""``results.jsonl``: one JSON object per finished trial, appended as trials finish, read back to resume.

Each line is written whole and flushed to disk before the next; a line cut short by a kill is dropped when the
file is next opened (the trial it belonged to is then finished again from its run directory). When a trial
appears more than once (``--retry-errors`` reran it), the last line counts.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

from simpact.core.io import atomic_write

RESULTS_NAME = "results.jsonl"
RUN_DEPENDENT = ("seconds", "sessions", "provenance")  # the clock, and which checkout ran it


def outcome_view(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its timings, session count and provenance: what two executors, or a killed and resumed
    bench, of the same code must agree on exactly."""
    return {k: v for k, v in record.items() if k not in RUN_DEPENDENT}


def _line(record: dict[str, Any]) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":"), default=str)


class ResultsLog:
    """The bench's results file; safe to append to from several threads."""

    def __init__(self, bench_dir: str | Path):
        self.path = Path(bench_dir) / RESULTS_NAME
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._drop_torn_tail()

    def _drop_torn_tail(self) -> None:
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(self.path, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def records(self) -> dict[str, dict[str, Any]]:
        """trial id -> its latest record."""
        out: dict[str, dict[str, Any]] = {}
        if not self.path.is_file():
            return out
        for line in self.path.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
                out[str(rec["trial"])] = rec
            except (ValueError, KeyError, TypeError):
                continue
        return out

    def append(self, record: dict[str, Any]) -> None:
        with self._lock, open(self.path, "a", encoding="utf-8") as f:
            f.write(_line(record) + "\n")
            f.flush()
            os.fsync(f.fileno())


def write_records(path: str | Path, records: list[dict[str, Any]]) -> Path:
    """Write ``records`` as a results file, one line each, in the order given (``--recompute``)."""
    return atomic_write(path, "".join(_line(r) + "\n" for r in records))
