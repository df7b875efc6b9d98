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
    assert set(parts) == {"fd", "paths", "rk4", "grad", "throughput", "float32", "compile", "forward"}
    numbers = [v for rows in parts.values() for row in rows for k, v in row.items()
               if isinstance(v, float) and k not in ("ratio_vs_musculax",)]
    assert numbers and all(math.isfinite(v) for v in numbers)
    text = doc.read_text()
    assert "## Performance suite (issue 10)" in text and "## Other section\n\nkept" in text
    assert "## Muscle-driven forward simulation vs OpenSim's Manager (issue 11)" in text


def test_forward_benchmark_smoke(tmp_path):
    """``--only forward`` at toy size (Tug_of_War_Millard, 20 ms): OpenSim's Manager at default and
    tight accuracy, the step search, one ``simulate`` and one ``simulate_batch`` call complete with
    finite numbers, and only the issue-11 section of the document is rewritten."""
    out = tmp_path / "fw.json"
    doc = tmp_path / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Performance suite (issue 10)\n\nkept\n")
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--smoke", "--only", "forward", "--json", str(out),
                        "--write", str(doc)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads(out.read_text())["results"]["forward"]
    assert {r["pattern"] for r in rows} == {"constant", "constant, per trajectory"}
    for row in rows:
        for k in ("opensim_s", "musculax_s", "ratio_single" if "batch" not in row else "ratio_batch"):
            assert math.isfinite(row[k]) and row[k] > 0, (k, row)
    assert all(math.isfinite(row["musculax_error"]) and math.isfinite(row["opensim_error"])
               for row in rows if "batch" not in row)
    text = doc.read_text()
    assert "## Performance suite (issue 10)\n\nkept" in text
    assert "| Tug_of_War_Millard | none | constant |" in text
