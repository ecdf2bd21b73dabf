"""schemathesis against the app's own OpenAPI schema, over HTTP to the real server.

Generated requests for every operation (positive: as the schema allows; negative:
violating it; plus schemathesis' coverage phase of boundary cases) must get documented
status codes, content types and headers, bodies matching the documented response
models, never a 5xx, and negative data must be rejected with a 4xx. Bounded: at most 10
examples per operation, a fixed seed, one worker, so the run is short and repeatable.

schemathesis runs as its own command (``python -m schemathesis.cli run``): its pytest
plugin (4.32) reads a private attribute that pytest 9 no longer has.
``positive_data_acceptance`` is left out on purpose: the schema can only say "a binary
file" for ``positions``, and random bytes the schema allows are rightly refused (415).
"""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

from svc_helpers import PYTHON


def test_api_conforms_to_its_schema(server, tmp_path: Path):
    junit = tmp_path / "schemathesis.xml"
    cmd = [
        PYTHON, "-m", "schemathesis.cli", "run", f"{server.url}/openapi.json",
        "--checks", "all", "--exclude-checks", "positive_data_acceptance",
        "--mode", "all", "--max-examples", "10", "--seed", "1", "--workers", "1",
        "--request-timeout", "30", "--generation-database", "none", "--no-color",
        "--report", "junit", "--report-junit-path", str(junit),
    ]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
    assert "passed" in run.stdout and "failed" not in run.stdout.split("SUMMARY")[-1]
    suites = ET.parse(junit).getroot()
    cases = suites.findall(".//testcase")
    tested = {c.get("name") for c in cases}
    assert {"POST /predict", "GET /healthz", "GET /readyz", "GET /model"} <= tested, tested
    assert not suites.findall(".//failure") and not suites.findall(".//error")
    assert "Traceback" not in server.log()
