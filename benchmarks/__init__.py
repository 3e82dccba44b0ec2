"""Benchmark scripts: each is run as `python benchmarks/<name>.py` and writes its report."""
