"""Planning: Algorithm 1 (sample, simulate, optimize, judge), its ablations and baseline, replanning, run directories.

from simpact.planning import plan, PlannerConfig
result = plan(observation, vlm=backend, config=PlannerConfig(k=10, k_max=13), run_dir="runs/x")
"""

from simpact.planning.config import CEMConfig, GaussianConfig, PlannerConfig, RecordSettings
from simpact.planning.planner import plan
from simpact.planning.results import PlanResult, PlanStep, StepVerdict

__all__ = [
    "CEMConfig",
    "GaussianConfig",
    "PlanResult",
    "PlanStep",
    "PlannerConfig",
    "RecordSettings",
    "StepVerdict",
    "plan",
]
