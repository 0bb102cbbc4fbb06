"""Benchmark and evaluation harness shared by the scripts in benchmarks/."""

from simpact.bench.table import print_figures, print_table, timeit

__all__ = ["print_figures", "print_table", "timeit"]
