"""Benchmarks: random problems, trials and tables shaped like the paper's."""
