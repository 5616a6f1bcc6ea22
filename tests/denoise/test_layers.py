"""The denoise package's dependencies run one way: the filters below the tuning and the colour segmenter.

Read from the source (AST), so the test fails on an import anywhere in a module, also inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DENOISE = ROOT / "selfmodel" / "denoise"
#: Above the filters: the tuning, the IFT-SVM fitting and the commands; they may import the segmenter.
UPPER = {"tune/loss.py", "tune/command.py", "tune/__main__.py", "iftsvm/fit.py", "iftsvm/scenes.py",
         "evaluate.py", "build.py", "figures.py"}
OURS = ("selfmodel", "sim", "hardware")
FORBIDDEN = ("selfmodel.denoise.tune.", "selfmodel.segment.", "selfmodel.run.", "selfmodel.run.cli.")


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(module, inside a function) for every import of the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module:
                out.extend([(child.module, in_function)])
            visit(child, inner)

    visit(tree, False)
    return out


def _files() -> list[Path]:
    extra = [ROOT / "selfmodel" / f for f in ("corrupt/noise.py", "base/checks.py", "metrics/image.py")]
    return sorted(DENOISE.rglob("*.py")) + extra


def test_no_function_level_import_of_the_project_s_own_modules():
    bad = [f"{p.relative_to(ROOT)}: {m}" for p in _files() for m, inside in _imports(p)
           if inside and m.split(".")[0] in OURS]
    assert bad == []


def test_filters_import_neither_the_tuning_nor_the_segmenter_nor_the_runner():
    bad = []
    for p in DENOISE.rglob("*.py"):
        if str(p.relative_to(DENOISE)) in UPPER:
            continue
        for m, _ in _imports(p):
            if (m + ".").startswith(FORBIDDEN):
                bad.append(f"{p.relative_to(ROOT)}: {m}")
    assert bad == []


def test_the_upper_modules_exist():  # the list above names real files (a rename must update it)
    assert all((DENOISE / f).is_file() for f in UPPER)
