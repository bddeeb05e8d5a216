"""The code stays as the README describes it: layers that only point down (import-linter), no lint
errors (ruff), no dead code (vulture); configured in pyproject.toml."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_tool(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_imports_follow_the_layers():
    pytest.importorskip("importlinter.cli", reason="import-linter is a test extra: pip install -e .[test]")
    out = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports; "
                          "sys.exit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_finds_nothing():
    pytest.importorskip("ruff", reason="ruff is a test extra: pip install -e .[test]")
    out = run_tool("ruff", "check", "--no-cache", ".")
    assert out.returncode == 0, out.stdout + out.stderr


def test_vulture_finds_no_dead_code():
    pytest.importorskip("vulture", reason="vulture is a test extra: pip install -e .[test]")
    out = run_tool("vulture")
    assert out.returncode == 0, out.stdout + out.stderr
