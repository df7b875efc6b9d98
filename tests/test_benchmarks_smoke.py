"""The performance suite runs end to end at toy sizes (issue 10): ``python -m benchmarks --smoke``.

Only that it completes with finite numbers is asserted; speed is measured in benchmarks/, never here."""

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_benchmark_suite_smoke(tmp_path):
    out = tmp_path / "bench.json"
    doc = tmp_path / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Other section\n\nkept\n")
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--smoke", "--json", str(out), "--write", str(doc)],
                       cwd=ROOT, capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads(out.read_text())
    parts = data["results"]
    assert set(parts) == {"fd", "paths", "rk4", "grad", "throughput", "float32", "compile"}
    numbers = [v for rows in parts.values() for row in rows for k, v in row.items()
               if isinstance(v, float) and k not in ("ratio_vs_musculax",)]
    assert numbers and all(math.isfinite(v) for v in numbers)
    text = doc.read_text()
    assert "## Performance suite (issue 10)" in text and "## Other section\n\nkept" in text
