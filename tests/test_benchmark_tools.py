"""The HLO bytes counter of ``benchmarks/hlo_bytes.py`` (issue 10): shapes to bytes, and a compiled
program's entry instructions charged to the source lines that emitted them.

The expected numbers are the arrays' sizes, worked out by hand from their shapes."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.hlo_bytes import _nbytes, bytes_by_source  # noqa: E402
from benchmarks.profile_kernels import source_of  # noqa: E402


def test_shape_bytes():
    assert _nbytes("f64[2,3]{1,0}") == 48
    assert _nbytes("(f64[2,3]{1,0}, s32[4]{0}, pred[])") == 48 + 16 + 1
    assert _nbytes("f32[]") == 4


def _scaled(x):
    return 2.0 * x + 1.0


def test_bytes_by_source_counts_operands_and_results():
    # one fused elementwise kernel on 1000 doubles: it reads 8000 bytes and writes 8000
    text = jax.jit(_scaled).lower(jnp.ones(1000)).compile().as_text()
    by, count = bytes_by_source(text, source_of(text))
    assert sum(by.values()) == 16000
    assert sum(count.values()) == 1
    (src,) = by
    assert "test_benchmark_tools.py" in src and "_scaled" in src
