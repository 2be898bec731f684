"""The code base passes its own linter, formatter and type checker.

ruff and mypy are both configured in pyproject.toml.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("ruff")
    cmd = [exe] if exe else [sys.executable, "-m", "ruff"]
    return subprocess.run([*cmd, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args", [("check", "."), ("format", "--check", ".")])
def test_ruff(args: tuple[str, ...]) -> None:
    proc = _ruff(*args)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy() -> None:
    """``mypy src/harmonic_gait`` (settings from ``[tool.mypy]``) reports no errors."""
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "src/harmonic_gait"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_string_holds_a_control_character_a_latex_backslash_made() -> None:
    """Docstrings carry maths (``\\gamma``, ``\\tfrac``) in ordinary strings, where a
    single backslash before ``a``, ``b``, ``f``, ``t`` or ``v`` is a control character
    (``\\bar`` a backspace and ``ar``) that Python accepts without a warning: no string
    constant of the package, the tests or the benchmarks holds one. (A tab would be
    legitimate in data; none is used.)"""
    import ast

    found = []
    for folder in ("src", "tests", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Constant) and isinstance(node.value, str):
                    # BEL, BS, TAB, VT, FF: \a \b \t \v \f (by code: not themselves here)
                    hits = [c for c in map(chr, (7, 8, 9, 11, 12)) if c in node.value]
                    if hits:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {hits!r}")
    assert not found, found
