"""The evaluation harness (``simpact bench``) and the table helpers shared by the scripts in benchmarks/."""

from simpact.bench.harness import recompute, run_bench
from simpact.bench.spec import BenchConfig, MethodSpec, TrialSpec, parse_method, parse_methods, parse_seeds
from simpact.bench.table import print_figures, print_table, timeit

__all__ = [
    "BenchConfig",
    "MethodSpec",
    "TrialSpec",
    "parse_method",
    "parse_methods",
    "parse_seeds",
    "print_figures",
    "print_table",
    "recompute",
    "run_bench",
    "timeit",
]
