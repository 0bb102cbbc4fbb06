"""The run's VLM: every call journaled in the run directory, identical requests answered once, at most
``concurrency`` calls in flight, tokens and cost counted per role, and the run's budget enforced.

``JournaledBackend(inner, run)`` is what the planner's stages and perception call. For each request:
1. its key (``simpact.planning.rundir.call_key``: the request's content and ``repeat``) is looked up among the
   replies of this run: an identical request asked before (a plural reference's members, a judge of a rollout
   judged already) gets that reply without a call; a concurrent identical request waits for the first one;
2. a finished call in the run directory is answered from its ``reply.json`` (resume);
3. otherwise ``Budget.start`` refuses the call if it would exceed ``max_calls`` or ``max_cost_usd``
   (``BudgetExceeded``, before anything is sent), and the inner backend is called under the concurrency
   semaphore. The reply's tokens (the provider's, else estimated) and cost (``simpact.vlm.prices``) are written
   to ``reply.json`` and added to ``stats``.
``reserve(requests)`` numbers the call folders of requests about to be asked concurrently in the order given,
so a run directory lists them the same way whichever answer arrives first.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from simpact.errors import BudgetExceeded, ConfigError
from simpact.planning.rundir import ImageHashes, RunDir, call_key
from simpact.vlm.prices import PriceTable, estimate_input_tokens, load_prices, usage
from simpact.vlm.protocol import VLMReply, VLMRequest

ROLE_STAGE = {
    "objects": "perception",
    "physics": "perception",
    "sample": "sampling",
    "optimize": "optimization",
    "select": "optimization",
    "judge": "judging",
    "verify": "judging",
}
STAGES = ("perception", "sampling", "optimization", "judging")
DEFAULT_OUTPUT_TOKENS = 1000  # a call's expected output before any reply of its role was seen (the budget's guess)


def stage_of(role: str) -> str:
    return ROLE_STAGE.get(role, "other")


@dataclass
class CallStats:
    """What the journal measured: provider calls made, calls answered from the run directory (resumed) or from
    an identical earlier request (deduplicated), tokens, cost and backend seconds per role. Tokens and cost of
    resumed calls count too: the run directory spent them."""

    calls: int = 0
    resumed: int = 0
    deduplicated: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    estimated_calls: int = 0  # calls whose tokens are estimates (the backend reported none)
    cost_usd: float = 0.0
    unpriced_calls: int = 0  # calls of a model the price table does not know
    seconds_by_role: dict[str, float] = field(default_factory=dict)
    tokens_by_role: dict[str, dict[str, int]] = field(default_factory=dict)
    calls_by_role: dict[str, int] = field(default_factory=dict)
    cost_by_role: dict[str, float] = field(default_factory=dict)
    intervals_by_role: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # perf_counter spans

    def add(
        self,
        role: str,
        seconds: float,
        tin: int,
        tout: int,
        cost: float | None = 0.0,
        *,
        call: bool = False,
        estimated: bool = False,
        start: float | None = None,
    ) -> None:
        self.seconds_by_role[role] = self.seconds_by_role.get(role, 0.0) + seconds
        if start is not None:
            self.intervals_by_role.setdefault(role, []).append((start, start + seconds))
        t = self.tokens_by_role.setdefault(role, {"input": 0, "output": 0})
        t["input"] += tin
        t["output"] += tout
        self.input_tokens += tin
        self.output_tokens += tout
        self.calls_by_role[role] = self.calls_by_role.get(role, 0) + int(call)
        if cost is None:
            self.unpriced_calls += 1
        else:
            self.cost_usd += cost
            self.cost_by_role[role] = self.cost_by_role.get(role, 0.0) + cost
        self.estimated_calls += int(estimated)

    def wall_seconds_by_role(self) -> dict[str, float]:
        """Per role, the time at least one of its calls was in flight (concurrent calls counted once)."""
        out = {}
        for role, spans in self.intervals_by_role.items():
            total, end = 0.0, float("-inf")
            for a, b in sorted(spans):
                if b > end:
                    total += b - max(a, end)
                    end = b
            out[role] = total
        return out

    def by_stage(self) -> dict[str, dict[str, Any]]:
        """Calls, tokens and cost per planning stage (perception, sampling, optimization, judging)."""
        out = {s: {"calls": 0, "input_tokens": 0, "output_tokens": 0, "cost_usd": 0.0} for s in STAGES}
        for role in set(self.calls_by_role) | set(self.tokens_by_role):
            d = out.setdefault(stage_of(role), {"calls": 0, "input_tokens": 0, "output_tokens": 0, "cost_usd": 0.0})
            d["calls"] += self.calls_by_role.get(role, 0)
            d["input_tokens"] += self.tokens_by_role.get(role, {}).get("input", 0)
            d["output_tokens"] += self.tokens_by_role.get(role, {}).get("output", 0)
            d["cost_usd"] += self.cost_by_role.get(role, 0.0)
        for d in out.values():
            d["cost_usd"] = round(d["cost_usd"], 6)
        return out

    def to_json(self) -> dict[str, Any]:
        """The summary that run.json, result.json, ``--json`` and the report show."""
        return {
            "calls": self.calls,
            "resumed": self.resumed,
            "deduplicated": self.deduplicated,
            "input_tokens": self.input_tokens,
            "output_tokens": self.output_tokens,
            "tokens_estimated_calls": self.estimated_calls,
            "cost_usd": round(self.cost_usd, 6),
            "unpriced_calls": self.unpriced_calls,
            "by_stage": self.by_stage(),
        }


def merge_vlm(*summaries: dict[str, Any]) -> dict[str, Any]:
    """The sum of several ``CallStats.to_json()`` (the attempts and feedback of one demo)."""
    out: dict[str, Any] = {
        "calls": 0,
        "resumed": 0,
        "deduplicated": 0,
        "input_tokens": 0,
        "output_tokens": 0,
        "tokens_estimated_calls": 0,
        "cost_usd": 0.0,
        "unpriced_calls": 0,
        "by_stage": {},
    }
    for s in summaries:
        for k in out:
            if k != "by_stage":
                out[k] += s.get(k, 0)
        for stage, d in s.get("by_stage", {}).items():
            acc = out["by_stage"].setdefault(
                stage, {"calls": 0, "input_tokens": 0, "output_tokens": 0, "cost_usd": 0.0}
            )
            for k in acc:
                acc[k] += d.get(k, 0)
    out["cost_usd"] = round(out["cost_usd"], 6)
    for d in out["by_stage"].values():
        d["cost_usd"] = round(d["cost_usd"], 6)
    return out


class Budget:
    """Limits on a run's VLM calls and cost, shared by every journal of the run (a demo's attempts included).

    A call is refused before it is sent when the calls so far plus the ones in flight reach ``max_calls``, or
    when the cost so far plus the estimates of the calls in flight and of this one would exceed
    ``max_cost_usd``; the estimate is the request's input tokens (counted as in ``simpact.vlm.prices``) and the
    mean output of earlier replies of its role, at the model's price."""

    def __init__(self, max_calls: int | None = None, max_cost_usd: float | None = None):
        self.max_calls, self.max_cost_usd = max_calls, max_cost_usd
        self.calls = 0
        self.cost_usd = 0.0
        self._in_flight_usd = 0.0
        self._outputs: dict[str, list[int]] = {}
        self._lock = threading.Lock()

    @property
    def limited(self) -> bool:
        return self.max_calls is not None or self.max_cost_usd is not None

    def expected_output(self, role: str) -> int:
        seen = self._outputs.get(role)
        return round(sum(seen) / len(seen)) if seen else DEFAULT_OUTPUT_TOKENS

    def start(self, request: VLMRequest, price: Any) -> float:
        """Count one call about to be sent; returns its cost estimate. Raises ``BudgetExceeded``."""
        with self._lock:
            est = 0.0
            if price is not None:
                est = price.cost(estimate_input_tokens(request), self.expected_output(request.role))
            if self.max_calls is not None and self.calls + 1 > self.max_calls:
                raise BudgetExceeded(
                    f"stopped before VLM call {self.calls + 1} ({request.role}): --max-calls "
                    f"{self.max_calls} reached; the run directory keeps everything so far, rerun "
                    "with a higher --max-calls to resume"
                )
            if self.max_cost_usd is not None and self.cost_usd + self._in_flight_usd + est > self.max_cost_usd:
                raise BudgetExceeded(
                    f"stopped before a {request.role} call estimated at ${est:.4f}: ${self.cost_usd:.4f} spent "
                    f"(+${self._in_flight_usd:.4f} in flight) of --max-cost-usd {self.max_cost_usd:g}; the run "
                    "directory keeps everything so far, rerun with a higher --max-cost-usd to resume"
                )
            self.calls += 1
            self._in_flight_usd += est
            return est

    def finish(self, role: str, estimate: float, cost: float | None, output_tokens: int | None) -> None:
        with self._lock:
            self._in_flight_usd = max(0.0, self._in_flight_usd - estimate)
            self.cost_usd += cost or 0.0
            if output_tokens is not None:
                self._outputs.setdefault(role, []).append(output_tokens)

    def add_spent(self, cost: float | None) -> None:
        """A call made earlier in this run directory (resumed): it counts against the limits."""
        with self._lock:
            self.calls += 1
            self.cost_usd += cost or 0.0


class JournaledBackend:
    """A VLM backend wrapper: journal, in-run deduplication, concurrency bound, tokens, cost and budget (see the
    module docstring). ``name``, ``model`` and ``options`` are the inner backend's."""

    def __init__(
        self,
        inner: Any,
        run: RunDir | None,
        *,
        concurrency: int = 8,
        budget: Budget | None = None,
        prices: PriceTable | None = None,
    ):
        if concurrency < 1:
            raise ConfigError(f"concurrency must be at least 1, got {concurrency}")
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.model = getattr(inner, "model", "")
        self.options = getattr(inner, "options", None)  # the failure policy reads max_retries from here
        self.run = run
        self.concurrency = concurrency
        self.budget = budget or Budget()
        base_url = getattr(self.options, "base_url", None)
        self.price = (prices or load_prices()).price(self.name, self.model, base_url)
        if self.price is None and self.budget.max_cost_usd is not None:
            raise ConfigError(
                f"--max-cost-usd needs a price for {self.name}:{self.model}, and the price table has "
                "none: add one to a file named by SIMPACT_PRICES (docs/vlm.md, 'Cost and budget')"
            )
        self.stats = CallStats()
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(concurrency)
        self._answers: dict[str, VLMReply] = {}
        self._key_locks: dict[str, threading.Lock] = {}
        self._tickets: dict[int, tuple[VLMRequest, int]] = {}
        self._image_hash = ImageHashes()

    def __repr__(self) -> str:
        return f"JournaledBackend({self.inner!r}, concurrency={self.concurrency})"

    # --- keys and numbering --------------------------------------------------------------------------------------
    def key(self, request: VLMRequest) -> str:
        if self.run is not None:
            return self.run.call_key(request, self.name, self.model)
        return call_key(request, self.name, self.model, self._image_hash)

    def reserve(self, requests: Sequence[VLMRequest]) -> None:
        """Number the call folders of ``requests`` now, in this order (they are about to run concurrently)."""
        if self.run is None:
            return
        with self._lock:
            for r in requests:
                self._tickets[id(r)] = (r, self.run.next_call_number())

    def _ticket(self, request: VLMRequest) -> int | None:
        with self._lock:
            t = self._tickets.pop(id(request), None)
        return t[1] if t is not None and t[0] is request else None

    # --- the call ---------------------------------------------------------------------------------------------
    def complete(self, request: VLMRequest) -> VLMReply:
        key = self.key(request)
        with self._lock:
            key_lock = self._key_locks.setdefault(key, threading.Lock())
        with key_lock:  # an identical request in flight: wait for its answer instead of asking again
            with self._lock:
                known = self._answers.get(key)
                if known is not None:
                    self.stats.deduplicated += 1
            if known is not None:
                self._ticket(request)
                return dataclasses.replace(known, input_tokens=0, output_tokens=0, latency_s=0.0)
            reply = self._resumed(request, key)
            if reply is None:
                reply = self._call(request, key)
            with self._lock:
                self._answers[key] = reply
            return reply

    def _resumed(self, request: VLMRequest, key: str) -> VLMReply | None:
        done = self.run.finished_call(key) if self.run is not None else None
        if done is None:
            return None
        self._ticket(request)
        rec = done[1]
        tin, tout = int(rec.get("input_tokens", 0) or 0), int(rec.get("output_tokens", 0) or 0)
        cost = rec.get("cost_usd", 0.0)
        self.budget.add_spent(cost)
        with self._lock:
            self.stats.resumed += 1
            self.stats.add(request.role, 0.0, tin, tout, cost)
        return VLMReply(text=rec["text"], model=rec.get("model", ""), input_tokens=0, output_tokens=0)

    def _call(self, request: VLMRequest, key: str) -> VLMReply:
        number = self._ticket(request)
        estimate = self.budget.start(request, self.price)  # raises BudgetExceeded before anything is written
        d = self.run.start_call(request, key, self.name, self.model, number) if self.run is not None else None
        t0 = time.perf_counter()
        try:
            with self._slots:
                reply = self.inner.complete(request)
        except BaseException as exc:
            self.budget.finish(request.role, estimate, None, None)
            with self._lock:
                self.stats.calls += 1
                self.stats.add(request.role, time.perf_counter() - t0, 0, 0, call=True, start=t0)
            if d is not None and self.run is not None:
                self.run.fail_call(d, exc)
            raise
        dt = time.perf_counter() - t0
        u = usage(request, reply, self.price) if isinstance(reply, VLMReply) and isinstance(reply.text, str) else None
        self.budget.finish(request.role, estimate, u.cost_usd if u else None, u.output_tokens if u else None)
        with self._lock:
            self.stats.calls += 1
            if u is None:
                self.stats.add(request.role, dt, 0, 0, call=True, start=t0)
            else:
                self.stats.add(
                    request.role,
                    dt,
                    u.input_tokens,
                    u.output_tokens,
                    u.cost_usd,
                    call=True,
                    estimated=u.estimated,
                    start=t0,
                )
        if d is not None and u is not None and self.run is not None:
            self.run.finish_call(d, key, reply, u)
        return reply
