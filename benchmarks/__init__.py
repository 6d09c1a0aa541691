"""lfplay benchmark suite: ``python benchmarks/run.py [--quick] --out DIR`` (see README.md)."""
