"""The performance suite runs end to end at toy sizes (issue 10): ``python -m benchmarks --smoke``.

Only that it completes with finite numbers is asserted; speed is measured in benchmarks/, never here.
The forward part (issue 11) runs once, on its own (``--only forward``); the whole-suite run resumes
from its JSON (``--resume``), so every part runs once and both document sections are written."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARTS = {"fd", "paths", "rk4", "grad", "throughput", "float32", "compile", "forward"}


def _bench(*args, timeout):
    return subprocess.run([sys.executable, "-m", "benchmarks", "--smoke", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def forward_part(tmp_path_factory):
    """``--only forward`` at toy size (Tug_of_War_Millard, 20 ms), writing a document that already
    has the issue-10 section."""
    d = tmp_path_factory.mktemp("forward")
    out, doc = d / "fw.json", d / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Performance suite (issue 10)\n\nkept\n")
    r = _bench("--only", "forward", "--json", out, "--write", doc, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, doc


def test_forward_benchmark_smoke(forward_part):
    """OpenSim's Manager at default and tight accuracy, the step search, one ``simulate`` and one
    ``simulate_batch`` call complete with finite numbers, and only the issue-11 section of the
    document is rewritten."""
    out, doc = forward_part
    data = json.loads(out.read_text())["results"]
    assert set(data) == {"forward"}
    rows = data["forward"]
    assert {r["pattern"] for r in rows} == {"constant", "constant, per trajectory"}
    for row in rows:
        for k in ("opensim_s", "musculax_s", "ratio_single" if "batch" not in row else "ratio_batch"):
            assert math.isfinite(row[k]) and row[k] > 0, (k, row)
    assert all(math.isfinite(row["musculax_error"]) and math.isfinite(row["opensim_error"])
               for row in rows if "batch" not in row)
    text = doc.read_text()
    assert "## Performance suite (issue 10)\n\nkept" in text
    assert "| Tug_of_War_Millard | none | constant |" in text


def test_benchmark_suite_smoke(forward_part, tmp_path):
    """Every other part, resumed from the forward part's JSON: one JSON with all parts, finite
    numbers, both sections written and the rest of the document kept."""
    out = tmp_path / "bench.json"
    shutil.copy(forward_part[0], out)
    doc = tmp_path / "BENCHMARKS.md"
    doc.write_text("# Benchmarks\n\n## Other section\n\nkept\n")
    r = _bench("--resume", "--json", out, "--write", doc, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    parts = json.loads(out.read_text())["results"]
    assert set(parts) == PARTS
    numbers = [v for rows in parts.values() for row in rows for k, v in row.items()
               if isinstance(v, float) and k not in ("ratio_vs_musculax",)]
    assert numbers and all(math.isfinite(v) for v in numbers)
    text = doc.read_text()
    assert "## Performance suite (issue 10)" in text and "## Other section\n\nkept" in text
    assert "## Muscle-driven forward simulation vs OpenSim's Manager (issue 11)" in text
    assert "| Tug_of_War_Millard | none | constant |" in text
