"""Coverage-guided fuzzing (atheris / libFuzzer) of the codec and ros_io decoders, a short bounded run.

The harness (tests/support/procs/fuzz_decoders.py) runs in a child process: libFuzzer owns the process and exits
when done. It starts from a seed corpus of valid messages; any exception other than ValueError /
MessageError is a crash (non-zero exit, the input saved in the corpus directory's parent).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("atheris", reason="atheris not installed (pip install atheris; x86-64 Linux wheels)")
pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parents[2]
HARNESS = ROOT / "tests" / "support" / "procs" / "fuzz_decoders.py"


def _fuzz(tmp_path: Path, runs: int, max_s: int, **env) -> subprocess.CompletedProcess:
    corpus = tmp_path / "corpus"
    corpus.mkdir(exist_ok=True)
    subprocess.run([sys.executable, str(HARNESS), "--write-seeds", str(corpus)], check=True, cwd=ROOT, timeout=60)
    return subprocess.run(
        [sys.executable, str(HARNESS), str(corpus), f"-runs={runs}", f"-max_total_time={max_s}", "-timeout=10",
         f"-artifact_prefix={tmp_path}/", "-print_final_stats=1"],
        cwd=ROOT, capture_output=True, text=True, timeout=max_s + 60, env={**os.environ, **env})


def test_decoders_survive_coverage_guided_fuzzing(tmp_path):
    proc = _fuzz(tmp_path, runs=20000, max_s=15)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Done" in proc.stderr and "cov:" in proc.stderr
    assert not list(tmp_path.glob("crash-*"))


def test_harness_reports_an_escaping_exception(tmp_path):
    proc = _fuzz(tmp_path, runs=1000, max_s=10, DEEPSPATIAL_FUZZ_CANARY="1")
    assert proc.returncode != 0
    assert "canary" in proc.stdout + proc.stderr and list(tmp_path.glob("crash-*"))


@pytest.mark.soak
@pytest.mark.timeout(900)
def test_decoders_long_fuzz(tmp_path):
    proc = _fuzz(tmp_path, runs=2_000_000, max_s=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
