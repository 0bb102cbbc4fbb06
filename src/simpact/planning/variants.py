"""The explicit registry of planner variants: the method and the paper's ablations and baseline, built from the
same stages (``simpact.planning.stages``), in a ``simpact.core.registry.Registry``: ``register`` raises on a
duplicate, ``get`` on an unknown name (listing the valid ones)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from simpact.core.registry import Registry
from simpact.planning.session import Session
from simpact.planning.stages import (
    cem,
    gaussian_sampling,
    judge_all,
    simulate_all,
    vlm_optimization,
    vlm_sampling,
    vlm_selection,
    vlm_verification,
)

StageFn = Callable[[Session, Callable[[str], None]], object]


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    stages: tuple[StageFn, ...]

    def run(self, session: Session, say: Callable[[str], None]) -> None:
        for stage in self.stages:
            if session.stop and stage is not simulate_all:
                break
            stage(session, say)


def _judge_initial(s: Session, say: Callable[[str], None]) -> None:
    if s.config.judge_initial:
        judge_all(s, say, [st.index for st in s.history if st.rollout is not None])


VARIANTS: Registry[Variant] = Registry("planner variant", accepts=lambda v: isinstance(v, Variant))


def register(variant: Variant) -> None:
    """Add ``variant`` under its name; a name already taken raises."""
    VARIANTS.register(variant.name, variant, description=variant.description)


def get(name: str) -> Variant:
    """The variant ``name``; an unknown name lists the valid ones."""
    return VARIANTS.get(name)


def names() -> list[str]:
    return VARIANTS.names()


def _builtin(name: str, description: str, parts: Sequence[StageFn]) -> None:
    register(Variant(name, description, tuple(parts)))


_builtin(
    "simpact",
    "Algorithm 1: VLM sampling, parallel rollouts, VLM optimization with judging",
    [vlm_sampling, simulate_all, _judge_initial, vlm_optimization],
)
_builtin(
    "no_sampler",
    "ablation: Gaussian pose-delta samples (5x K) instead of the VLM sampler, then the VLM optimizer",
    [gaussian_sampling, simulate_all, _judge_initial, vlm_optimization],
)
_builtin(
    "no_sim",
    "ablation (proposer-verifier): the VLM proposes and verifies its own proposals, no rollouts",
    [vlm_sampling, vlm_verification],
)
_builtin(
    "no_optimizer",
    "ablation: the VLM selects the best of the K initial rollouts",
    [vlm_sampling, simulate_all, _judge_initial, vlm_selection],
)
_builtin(
    "cem", "baseline (Prompting-with-the-Future): Gaussian 6-D deltas, CEM with the VLM picking group winners", [cem]
)
