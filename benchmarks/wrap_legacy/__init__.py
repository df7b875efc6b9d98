"""Frozen copy of the wrapping geometry at the start of branch ``wrapfast`` (commit 9bcae60).

``muscle_path.py``, ``geometry.py`` and ``ellipsoid.py`` as they were before issue 10 item 4
(fixed-count Newton/slide/pass loops, every segment evaluated in every pass). Only used by
``benchmarks/bench_wrap_geometry.py`` (before/after ratios) and ``benchmarks/make_wrap_reference.py``
(the reference values of ``tests/data/wrap_reference.npz``); not part of the package.
"""
