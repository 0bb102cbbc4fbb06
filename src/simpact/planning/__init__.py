"""Planning: Algorithm 1 (sample, simulate, optimize, judge), its ablations and baseline, replanning, run directories.

    from simpact.planning import plan, PlannerConfig
    result = plan(observation, vlm=backend, config=PlannerConfig(k=10, k_max=13), run_dir="runs/x")
"""

from simpact.planning.planner import (
    CEMConfig,
    GaussianConfig,
    PlannerConfig,
    PlanResult,
    PlanStep,
    RecordSettings,
    StepVerdict,
    plan,
)

__all__ = ["CEMConfig", "GaussianConfig", "PlanResult", "PlanStep", "PlannerConfig", "RecordSettings", "StepVerdict",
           "plan"]
