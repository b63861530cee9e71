"""The shape of the code: no function outside the numba kernels is longer than :data:`MAX_LINES` lines.

A function's length is counted from its ``def`` line to its last line (docstring included, decorators not);
a nested function counts on its own and inside its parent. Functions compiled by numba (decorated with
``njit`` or ``jit``, bare or called, as ``numba.njit`` or imported) are exempt: splitting a kernel costs
speed. Every other long function is listed by file, name, line and length.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "driveobs"
MAX_LINES = 100
_NUMBA_DECORATORS = frozenset({"njit", "jit"})

#: (file relative to src/driveobs, function) pairs still over the limit while the helper who owns the file
#: splits them; the lead empties this set once they land. Each entry says who is on it.
EXEMPT: frozenset[tuple[str, str]] = frozenset()


def _decorator_name(node: ast.expr) -> str:
    """``njit`` for ``@njit``, ``@njit(cache=True)``, ``@numba.njit(...)``; "" for anything else."""
    if isinstance(node, ast.Call):
        node = node.func
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    return ""


def _is_numba(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any(_decorator_name(d) in _NUMBA_DECORATORS for d in fn.decorator_list)


def long_functions(source: str, limit: int = MAX_LINES) -> list[tuple[str, int, int]]:
    """``(name, first line, length)`` of every function in ``source`` longer than ``limit`` lines, numba
    kernels excepted."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _is_numba(node):
            assert node.end_lineno is not None
            length = node.end_lineno - node.lineno + 1
            if length > limit:
                out.append((node.name, node.lineno, length))
    return sorted(out, key=lambda item: item[1])


def _all_long() -> dict[tuple[str, str], str]:
    found: dict[tuple[str, str], str] = {}
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        for name, line, length in long_functions(path.read_text(encoding="utf-8")):
            found[(rel, name)] = f"src/driveobs/{rel}:{line} {name}: {length} lines"
    return found


def test_the_sources_are_found() -> None:
    files = list(SRC.rglob("*.py"))
    assert len(files) > 50 and SRC / "model.py" in files


def test_no_function_is_longer_than_the_limit() -> None:
    offenders = [text for key, text in _all_long().items() if key not in EXEMPT]
    assert not offenders, f"functions over {MAX_LINES} lines (split them):\n" + "\n".join(offenders)


def test_no_exemption_is_stale() -> None:
    """An exempt function that is now short (or gone) must leave :data:`EXEMPT`."""
    long = _all_long()
    stale = sorted(f"{file}: {name}" for file, name in EXEMPT if (file, name) not in long)
    assert not stale, "remove from EXEMPT (no longer over the limit):\n" + "\n".join(stale)


def _body(n: int) -> str:
    return "".join(f"    x{i} = {i}\n" for i in range(n))


@pytest.mark.parametrize(
    "decorator", ["@njit", "@njit(cache=True)", "@numba.njit(cache=True, error_model='numpy')", "@jit(nopython=True)"]
)
def test_numba_kernels_are_exempt(decorator: str) -> None:
    source = f"{decorator}\ndef kernel():\n{_body(150)}"
    assert long_functions(source) == []


def test_a_long_function_is_reported_with_its_line_and_length() -> None:
    lines = ["import functools", "", "", "@functools.cache", "def short():", *_body(5).splitlines(), "", ""]
    lines += ["class A:", "    def long(self):", *(f"        y{i} = {i}" for i in range(100))]
    assert long_functions("\n".join(lines)) == [("long", 14, 101)]
    assert lines[13] == "    def long(self):"
    assert long_functions(f"def exactly():\n{_body(99)}") == []  # 100 lines: at the limit, not over it
    inner = "".join("    " + line for line in _body(101).splitlines(True))
    assert long_functions(f"def nested():\n    def inner():\n{inner}") == [("nested", 1, 103), ("inner", 2, 102)]
