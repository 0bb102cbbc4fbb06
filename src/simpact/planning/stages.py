"""The stages planner variants are built from. Each takes the ``Session`` and appends to its history.

    vlm_sampling      K proposals from ceil(K / proposals_per_call) sampling calls (role "sample"), concurrent
    gaussian_sampling n proposals of random 6-D gripper pose deltas (no VLM)
    simulate_all      roll out every step not yet simulated, in parallel
    judge_all         judge rollouts that do not depend on each other (judge_initial), concurrent
    vlm_optimization  up to K_max - K optimizer calls (role "optimize") with every rollout so far, each result
                      rolled out and judged (role "judge"), stopping at the first success: sequential, since
                      each optimizer call sees the verdicts before it
    vlm_selection     the VLM picks the best rollout of a group (role "select")
    vlm_verification  the VLM predicts each proposal's success without simulation (role "verify"), concurrent
    cem               the cross-entropy method over 6-D deltas with the VLM picking each group's best (the
                      groups of one iteration concurrent)

Concurrent calls are at most ``PlannerConfig.concurrency`` at a time (``Session.ask_many``); their results are
used in the order they were asked, so a run does not depend on which answer arrives first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from simpact.actions.primitives import ActionProposal, MoveDelta
from simpact.planning.context import Figures, proposal_json
from simpact.planning.results import StepVerdict
from simpact.planning.session import Session

Say = Callable[[str], None]


def vlm_sampling(s: Session, say: Say) -> list[int]:
    from simpact.vlm.prompts import sample_prompt
    from simpact.vlm.schemas import SampleProposalSetWire, action_validator

    cfg = s.config
    validate = action_validator("sample", start=s.start, workspace=s.workspace, limits=cfg.motion)
    counts = [min(cfg.proposals_per_call, cfg.k - produced) for produced in range(0, cfg.k, cfg.proposals_per_call)]
    say(f"sampling: {len(counts)} call(s) for {cfg.k} proposal(s)")
    asks = []
    for call, n in enumerate(counts):
        figs = s.figures()
        s.image(figs)
        prompt = sample_prompt(s.instruction, s.context, n, image_names=figs.names)
        context = {
            "instruction": s.instruction,
            "scene": s.context,
            "n_proposals": n,
            "call_index": call,
            "seed": cfg.seed + call,
        }
        # Every call may send the same prompt: ``repeat`` keeps them distinct requests (and answers).
        req = figs.request("sample", prompt, SampleProposalSetWire, context, repeat=call)
        asks.append((req, validate))
    out: list[int] = []
    for n, (reply, err, raw) in zip(counts, s.ask_many(asks), strict=True):
        out += s.add_from_reply("sample", reply, err, raw, n)
    return out


def _clipped_delta_proposal(s: Session, x: np.ndarray, what: str) -> tuple[ActionProposal, np.ndarray]:
    """``x`` (n_steps * 6: dx, dy, dz in metres, droll, dpitch, dyaw in radians) as ``move`` actions; each
    translation is clipped so that the TCP stays 1 mm inside the workspace (uninformed samples are then feasible)."""
    X = np.asarray(x, float).reshape(-1, 6).copy()
    ws = s.workspace
    lo = np.array([ws.x[0], ws.y[0], ws.z[0]]) + 1e-3
    hi = np.array([ws.x[1], ws.y[1], ws.z[1]]) - 1e-3
    p = np.array(s.start.pose.position, float)
    actions = []
    for row in X:
        target = np.clip(p + row[:3], lo, hi)
        row[:3] = target - p
        p = target
        actions.append(
            MoveDelta(
                delta_x=float(row[0]),
                delta_y=float(row[1]),
                delta_z=float(row[2]),
                delta_roll=float(row[3]),
                delta_pitch=float(row[4]),
                delta_yaw=float(row[5]),
            )
        )
    return ActionProposal(description=what, action_sequence=tuple(actions)), X.ravel()


def _std(n_steps: int, t: float, r: float) -> np.ndarray:
    return np.tile([t, t, t, r, r, r], n_steps)


def gaussian_sampling(s: Session, say: Say) -> list[int]:
    g = s.config.gaussian
    n = g.multiplier * s.config.k
    say(f"sampling {n} random pose-delta sequences")
    std = _std(g.n_steps, g.translation_std_m, g.rotation_std_rad)
    out = []
    for _ in range(n):
        prop, x = _clipped_delta_proposal(s, s.rng.normal(0.0, std), "random Gaussian gripper pose deltas")
        out.append(s.add("gaussian", prop, params=x))
    return out


def simulate_all(s: Session, say: Say) -> None:
    todo = [st.index for st in s.history if st.waypoints and st.rollout is None]
    if todo:
        say(f"rolling out {len(todo)} proposal(s)")
        s.simulate(todo)


def judge_all(s: Session, say: Say, indices: Sequence[int]) -> bool:
    """Judge ``indices`` (concurrently); True (and ``s.stop``) if one succeeds, the first in order reported."""
    for i, v in zip(indices, s.judge_many(indices), strict=True):
        if v is not None and v.success:
            say(f"step {i} judged successful")
            s.stop = True
            return True
    return False


def _image_plan(s: Session, indices: Sequence[int], budget: int) -> tuple[set[int], bool]:
    """Which entries carry screenshots within ``budget`` images: all snapshots if they fit, else final
    screenshots only, for the latest entries first."""
    n_all = sum(len(r.snapshots) for i in indices if (r := s.history[i].rollout) is not None)
    if n_all <= budget:
        return set(indices), False
    with_rollout = [i for i in indices if s.history[i].rollout is not None]
    return set(with_rollout[-budget:]), True


def _entries(s: Session, indices: Sequence[int], figs: Figures, final_only: bool = False) -> list[dict]:
    keep, finals = _image_plan(s, indices, s.config.max_images)
    return [s.entry(i, figs if i in keep else None, final_only=final_only or finals) for i in indices]


def vlm_optimization(s: Session, say: Say) -> None:
    from simpact.vlm.prompts import optimize_prompt
    from simpact.vlm.schemas import OptimizeProposalSetWire, action_validator

    cfg = s.config
    if s.stop:
        return
    validate = action_validator("optimize", start=s.start, workspace=s.workspace, limits=cfg.motion)
    for it in range(cfg.k_max - cfg.k):
        say(f"optimization iteration {it + 1} of {cfg.k_max - cfg.k}")
        figs = s.figures()
        shown = [st.index for st in s.history if st.proposal is not None]
        entries = _entries(s, shown, figs)
        context = {
            "instruction": s.instruction,
            "scene": s.context,
            "rollouts": entries,
            "iteration": it,
            "seed": cfg.seed + 1000 + it,
        }
        prompt = optimize_prompt(s.instruction, s.context, entries)
        req = figs.request("optimize", prompt, OptimizeProposalSetWire, context)
        reply, err, raw = s.ask(req, validate)
        idx = s.add_from_reply("optimize", reply, err, raw, 1, iteration=it + 1)
        s.simulate(idx)
        if judge_all(s, say, idx):
            return


def select(s: Session, indices: Sequence[int]) -> int | None:
    """The history index the VLM picks among ``indices`` (role "select"), or None if the call failed."""
    return select_many(s, [indices])[0]


def select_many(s: Session, groups: Sequence[Sequence[int]]) -> list[int | None]:
    """``select`` for independent groups, concurrently; a group of one needs no call."""
    from simpact.vlm.prompts import select_prompt
    from simpact.vlm.schemas import SelectWire, select_validator

    out: list[int | None] = [g[0] if len(g) == 1 else None for g in groups]
    asks = []
    for n, indices in enumerate(groups):
        if len(indices) < 2:
            continue
        figs = s.figures()
        entries = _entries(s, indices, figs, final_only=True)
        context = {"instruction": s.instruction, "scene": s.context, "rollouts": entries}
        req = figs.request("select", select_prompt(s.instruction, s.context, entries), SelectWire, context)
        asks.append((n, req, select_validator(len(indices))))
    answers = s.ask_many([(req, v) for _, req, v in asks])
    for (n, _, _), (reply, _, _) in zip(asks, answers, strict=True):
        if reply is not None and reply.parsed is not None:
            out[n] = groups[n][int(reply.parsed.best_index)]  # type: ignore[attr-defined]
    return out


def vlm_selection(s: Session, say: Say) -> None:
    """no_optimizer: the VLM selects the best initial rollout; the judge then says whether it succeeds."""
    if s.stop:
        return
    pool = [st.index for st in s.history if st.rollout is not None]
    say(f"selecting the best of {len(pool)} rollouts")
    best = select(s, pool)
    if best is not None:
        s.chosen = best
        s.judge(best)


def vlm_verification(s: Session, say: Say) -> None:
    """no_sim: the VLM predicts, without any rollout, whether each proposal succeeds; the best prediction wins."""
    from simpact.vlm.prompts import verify_prompt
    from simpact.vlm.schemas import VerifyWire

    cands = [st.index for st in s.history if st.waypoints]
    say(f"verifying {len(cands)} proposal(s)")
    asks = []
    for i in cands:
        figs = s.figures()
        s.image(figs)
        pj = proposal_json(s.history[i].proposal)  # type: ignore[arg-type]
        prompt = verify_prompt(s.instruction, s.context, pj, image_names=figs.names)
        context = {"instruction": s.instruction, "scene": s.context, "proposal": pj}
        asks.append((figs.request("verify", prompt, VerifyWire, context), None))
    for i, (reply, _, _) in zip(cands, s.ask_many(asks), strict=True):
        if reply is not None and reply.parsed is not None:
            p = reply.parsed
            s.set_verdict(i, StepVerdict(bool(p.success), str(p.reasoning), float(p.score), "verify"))  # type: ignore[attr-defined]
    judged = [s.history[i] for i in cands if s.history[i].verdict is not None]
    if judged:
        s.chosen = max(judged, key=lambda st: (st.verdict.success, st.verdict.score, -st.index)).index  # type: ignore[union-attr]


def cem(s: Session, say: Say) -> None:
    """Prompting-with-the-Future: sample ``samples`` Gaussian 6-D delta sequences, simulate all, show ``shown``
    of them in groups of ``group_size``, the VLM's group winners are the elites, refit mean and full covariance;
    after the last iteration the VLM picks the best elite and the judge rules on it."""
    c = s.config.cem
    dim = 6 * c.n_steps
    mu = np.zeros(dim)
    cov = np.diag(_std(c.n_steps, c.translation_std_m, c.rotation_std_rad) ** 2)
    winners: list[int] = []
    for it in range(c.iterations):
        say(f"CEM iteration {it + 1} of {c.iterations}: {c.samples} samples")
        X = s.rng.multivariate_normal(mu, cov, size=c.samples, method="svd")
        idx = []
        for x in X:
            prop, xc = _clipped_delta_proposal(s, x, f"CEM iteration {it + 1} sample")
            idx.append(s.add("cem", prop, iteration=it + 1, params=xc))
        s.simulate(idx)
        ok = [i for i in idx if (r := s.history[i].rollout) is not None and r.ok]
        rest = [i for i in idx if i not in set(ok) and s.history[i].rollout is not None]
        order = [int(v) for v in s.rng.permutation(ok)] + [int(v) for v in s.rng.permutation(rest)]
        shown = order[: c.shown]
        groups = [shown[g : g + c.group_size] for g in range(0, len(shown), c.group_size)]
        winners = [w for w in select_many(s, groups) if w is not None]
        if len(winners) >= 2:
            P = np.array([s.history[w].params for w in winners])
            mu = P.mean(axis=0)
            cov = np.cov(P, rowvar=False) + c.covariance_reg * np.eye(dim)
        elif winners:
            mu = np.array(s.history[winners[0]].params)
    best = select(s, winners)
    if best is not None:
        s.chosen = best
        s.judge(best)
