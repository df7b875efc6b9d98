"""musculax benchmarks: ``python -m benchmarks`` runs the performance suite (benchmarks/suite.py)."""
