"""Sphinx configuration of the driveobs documentation (``make docs``: ``sphinx-build -W``, warnings are errors).

The API pages are built from the NumPy docstrings (napoleon). The gallery pages (one per ``examples/*.py``)
and the pages per paper section are generated here, before the build, into ``_gen/``: the paper's pages
from the table of results that ``driveobs paper`` derives (``driveobs.studies.paper.analysis.RESULTS``) and
from the scenario files, so that they cannot drift from the code.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "src"))

from driveobs.studies.paper.analysis import RESULTS  # noqa: E402
from driveobs.version import __version__  # noqa: E402

project = "driveobs"
author = "driveobs developers"
release = version = __version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "sphinx.ext.viewcode"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes" as fields: no second description of a dataclass field
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_typehints = "description"
autodoc_member_order = "bysource"
suppress_warnings = ["ref.python"]  # a type named in a docstring that Sphinx cannot resolve is not an error
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_title = f"driveobs {release}"

SECTIONS = {
    "2": ("DC machines", "test_paper_dc.py"),
    "3": ("Synchronous machines: WRSM, HESM, IPMSM, SPMSM, SyRM", "test_paper_sm.py"),
    "4": ("The induction machine", "test_paper_im.py"),
    "5": ("Simulation studies", "test_scenarios.py"),
    "6": ("Experimental results: bench recordings", "test_estimate.py"),
}


def _title(text: str, mark: str = "=") -> str:
    return f"{text}\n{mark * len(text)}\n"


def _examples() -> dict[str, tuple[str, list[str]]]:
    """Example stem -> (its docstring, the paper sections it names)."""
    out = {}
    for script in sorted((ROOT / "examples").glob("*.py")):
        doc = ast.get_docstring(ast.parse(script.read_text())) or ""
        sections = sorted(set(re.findall(r"\b(\d)(?:\.\d)*", " ".join(re.findall(r"sections? [\d.\- ,]+", doc)))))
        out[script.stem] = (doc, sections)
    return out


def _code_of(row: object) -> str:
    fn = row.derive  # type: ignore[attr-defined]
    fn = getattr(fn, "func", fn)
    module, name = getattr(fn, "__module__", ""), getattr(fn, "__qualname__", "")
    return f":func:`~{module}.{name}`" if module and name and "<" not in name else "(see the table)"


def _paper_page(num: str, title: str, test: str, examples: dict[str, tuple[str, list[str]]]) -> str:
    lines = [_title(f"Section {num}: {title}"), ""]
    rows = [r for r in RESULTS if r.section.split(".")[0] == num]
    if rows:
        lines += [
            f"Every result of section {num} that ``driveobs paper`` derives and compares with the print",
            "(``driveobs.studies.paper.analysis.RESULTS``); the derivation is the function named, the",
            f"assertions are in ``tests/{test}``.",
            "",
            ".. list-table::",
            "   :header-rows: 1",
            "",
            "   * - section",
            "     - equation",
            "     - result",
            "     - kind",
            "     - derived by",
        ]
        for r in rows:
            lines += [
                f"   * - {r.section}",
                f"     - ``{r.equation}``",
                f"     - {r.title.replace('|', '/')}",
                f"     - {r.kind}",
                f"     - {_code_of(r)}",
            ]
    if num == "5":
        lines += [
            "``driveobs reproduce NAME --out DIR`` runs a study of ``scenarios/``"
            " (:func:`driveobs.studies.reproduce.reproduce`); the physics is asserted in ``tests/test_scenarios.py``.",
            "",
        ]
        for f in sorted((ROOT / "scenarios").glob("*.toml")):
            sc = tomllib.loads(f.read_text())["scenario"]
            lines += [f"- ``{f.stem}``: {sc.get('title', '')} ({sc.get('paper', '')})"]
    if num == "6":
        lines += [
            "``driveobs estimate RECORDING --mapping MAP.toml --config CFG.toml --out DIR`` runs the EKFs and the",
            "monitor on a recording (``driveobs.studies.estimate``); configurations in ``examples/configs/``,",
            "recordings in ``examples/recordings/``; asserted in ``tests/test_estimate.py``.",
        ]
    shown = [stem for stem, (_, secs) in examples.items() if num in secs]
    if shown:
        lines += ["", "Examples:", ""] + [f"- :doc:`../gallery/{stem}`" for stem in shown]
    lines += ["", "Every output folder of these commands becomes one HTML file with ``driveobs report DIR``."]
    return "\n".join(lines) + "\n"


def _gallery_page(stem: str, doc: str) -> str:
    first, _, rest = doc.partition("\n")
    return "\n".join(
        [
            _title(f"{stem}.py"),
            "",
            f"**{first.strip()}**",
            "",
            rest.strip(),
            "",
            f".. literalinclude:: ../../../../examples/{stem}.py",
            "   :language: python",
            "   :lines: 1-",
            "",
        ]
    )


def _generate() -> None:
    gen = HERE / "_gen"
    examples = _examples()
    files: dict[Path, str] = {}
    for stem, (doc, _) in examples.items():
        files[gen / "gallery" / f"{stem}.rst"] = _gallery_page(stem, doc)
    for num, (title, test) in SECTIONS.items():
        files[gen / "paper" / f"section-{num}.rst"] = _paper_page(num, title, test, examples)
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
    for stale in gen.rglob("*.rst"):
        if stale not in files:
            stale.unlink()


_generate()
