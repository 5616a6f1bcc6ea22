"""The dependency direction of docs/architecture.md, enforced: an import graph of ``selfmodel/``, ``sim/`` and
``hardware/`` parsed with ``ast`` (imports at module level and inside functions alike), checked for cycles, for
imports of a higher layer, and for function-level imports of the project's own modules.

A new module belongs to a layer by the longest prefix in :data:`LAYERS` that names it; a module no prefix names
fails the test, so every new file is placed on purpose.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("selfmodel", "sim", "hardware")

# Lowest first: one layer a folder (or a few), so ``ls selfmodel/`` reads as the layers. A module may import its
# own layer and every layer below, never one above. An entry names a module and everything under it; "=name"
# names that module alone; the longest entry that names a module decides its layer.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    # what every layer may use: atomic writes, user errors, value and finite checks, a command's arguments,
    # building from a config (hardware uses these too)
    ("base", ("=selfmodel", "selfmodel.base")),
    # the config's allowed values, and the command line checked before Hydra composes it
    ("config", ("selfmodel.config",)),
    # training's machinery: checkpoints, Lightning callbacks, loggers, the progress bar, the LR schedule, a
    # run's history over resumes, the data module as Lightning's (scoring imports none of the Lightning side)
    ("training", ("selfmodel.training",)),
    # pure operations and the file formats: the simulator, the corruptions and the sensor model, metrics, the
    # positional encoding, the colour threshold, the recording format that the data modules read and hardware
    # writes
    ("ops", ("sim", "selfmodel.encoding", "selfmodel.corrupt", "selfmodel.metrics", "selfmodel.segment.color",
             "hardware.recording")),
    # the data modules and the backgrounds (composited or rendered scenes) they put behind the arm
    ("data", ("selfmodel.data", "selfmodel.background")),
    # the stages of the image-to-mask path, and the drivers of the real arm
    ("stages", ("selfmodel.denoise", "selfmodel.segment", "hardware")),
    ("pipeline", ("selfmodel.pipeline",)),
    ("selfmodel", ("selfmodel.ffksm",)),
    ("tasks", ("selfmodel.tasks",)),
    ("kinds", ("selfmodel.model_kinds",)),
    # the runner, the whole-run config check and the command line of train.py / evaluate.py
    ("run", ("selfmodel.run",)),
    ("report", ("selfmodel.report",)),
)
# Modules that must not import any project module at all (hardware/recording.py relies on this for its
# atomic writes; every command on its user errors).
STRICT_LEAVES = ("selfmodel.base.atomic", "selfmodel.base.errors")

@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported project module
    line: int
    in_function: bool  # inside a function (or a script's ``if __name__ == "__main__":``), run after import


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mods[module_name(path)] = path
    return mods


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` refers to: itself, or its longest prefix that is a module."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in modules:
            return candidate
    return None


class _Collector(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, modules: dict[str, Path]) -> None:
        self.module, self.is_package, self.modules = module, is_package, modules
        self.depth = 0
        self.found: list[Import] = []

    def _add(self, name: str, line: int) -> None:
        target = _resolve(name, self.modules)
        if target is not None and target != self.module:
            self.found.append(Import(self.module, target, line, self.depth > 0))

    def visit_FunctionDef(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    def visit_AsyncFunctionDef(self, node) -> None:
        self.visit_FunctionDef(node)

    def visit_Lambda(self, node) -> None:
        self.visit_FunctionDef(node)

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        is_main = (
            isinstance(test, ast.Compare) and isinstance(test.left, ast.Name) and test.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in test.comparators)
        )
        if is_main:
            self.visit_FunctionDef(node)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            package = self.module.split(".") if self.is_package else self.module.split(".")[:-1]
            base = package[: len(package) - (node.level - 1)]
            stem = ".".join([*base, node.module] if node.module else base)
        else:
            stem = node.module or ""
        for alias in node.names:
            # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name`` imports mod
            self._add(f"{stem}.{alias.name}" if f"{stem}.{alias.name}" in self.modules else stem, node.lineno)


def collect_imports(modules: dict[str, Path]) -> list[Import]:
    out = []
    for name, path in modules.items():
        collector = _Collector(name, path.name == "__init__.py", modules)
        collector.visit(ast.parse(path.read_text(), filename=str(path)))
        out += collector.found
    return out


def layer_of(module: str) -> int | None:
    best, best_len = None, -1
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if prefix.startswith("="):
                matches = module == prefix[1:]
            else:
                matches = module == prefix or module.startswith(prefix + ".")
            if matches and len(prefix) > best_len:
                best, best_len = rank, len(prefix)
    return best


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph ``edges`` as [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (cycle := visit(node)) is not None:
            return cycle
    return None


MODULES = project_modules()
IMPORTS = collect_imports(MODULES)


def test_the_parser_sees_both_kinds_of_import(tmp_path):
    tree = ast.parse(
        "import selfmodel.base.atomic\n\ndef f():\n    from selfmodel.base.builders import build_datamodule\n")
    collector = _Collector("selfmodel.run.cli", False, MODULES)
    collector.visit(tree)
    assert [(i.target, i.in_function) for i in collector.found] == [
        ("selfmodel.base.atomic", False), ("selfmodel.base.builders", True)
    ]
    # ``from package import module`` is an import of the module; relative imports resolve
    collector = _Collector("selfmodel.tasks.command", False, MODULES)
    collector.visit(ast.parse("from selfmodel.tasks import settings\nfrom .runners import run_task\n"))
    assert [i.target for i in collector.found] == ["selfmodel.tasks.settings", "selfmodel.tasks.runners"]
    # a script block runs after import, like a function
    collector = _Collector("selfmodel.run.cli", False, MODULES)
    collector.visit(ast.parse("if __name__ == '__main__':\n    from selfmodel.run.train import train\n"))
    assert [(i.target, i.in_function) for i in collector.found] == [("selfmodel.run.train", True)]


def test_find_cycle_finds_one_and_only_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_layer_of_names_modules_by_prefix():
    assert LAYERS[layer_of("selfmodel")][0] == "base"
    assert layer_of("selfmodel.unplaced") is None  # the package's own entry does not cover its modules
    assert LAYERS[layer_of("selfmodel.segment.color")][0] == "ops"  # the longest prefix wins
    assert LAYERS[layer_of("selfmodel.segment.module")][0] == "stages"
    assert LAYERS[layer_of("sim.anything_new")][0] == "ops"


def test_every_module_has_a_layer():
    missing = sorted(m for m in MODULES if layer_of(m) is None)
    assert not missing, f"modules in no layer of LAYERS (add them where they belong): {missing}"


def test_no_import_cycle():
    edges: dict[str, set[str]] = {}
    for imp in IMPORTS:
        edges.setdefault(imp.source, set()).add(imp.target)
    cycle = find_cycle(edges)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_check_sees_a_cycle_hidden_in_a_function():
    imports = [*IMPORTS, Import("selfmodel.base.atomic", "selfmodel.run.cli", 1, True)]
    edges: dict[str, set[str]] = {}
    for imp in imports:
        edges.setdefault(imp.source, set()).add(imp.target)
    cycle = find_cycle(edges)
    assert cycle is not None and "selfmodel.base.atomic" in cycle


def test_no_upward_import():
    names = [name for name, _ in LAYERS]
    upward = [
        f"{MODULES[i.source].relative_to(ROOT)}:{i.line}: {i.source} ({names[layer_of(i.source)]}) imports "
        f"{i.target} ({names[layer_of(i.target)]})"
        for i in IMPORTS
        if layer_of(i.source) is not None and layer_of(i.target) is not None
        and layer_of(i.target) > layer_of(i.source)
    ]
    assert not upward, "imports of a higher layer:\n" + "\n".join(upward)


def test_strict_leaves_import_nothing_of_the_project():
    found = [f"{i.source} imports {i.target}" for i in IMPORTS if i.source in STRICT_LEAVES]
    assert not found, found


def test_no_new_function_level_import_of_the_project():
    inside = {(i.source, i.target) for i in IMPORTS if i.in_function}
    new = sorted(inside)
    where = [f"{MODULES[s].relative_to(ROOT)}: imports {t} inside a function" for s, t in new]
    assert not new, "import the project's modules at the top of the file:\n" + "\n".join(where)


@pytest.mark.parametrize("entry", ["train", "evaluate"])
def test_entry_points_go_through_the_cli(entry):
    """An entry point imports the cli and its own runner, nothing else of the project (so ``evaluate.py``
    imports nothing of training)."""
    tree = ast.parse((ROOT / f"{entry}.py").read_text())
    targets = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    project = {t for t in targets if t.split(".")[0] in PACKAGES}
    assert project == {"selfmodel.run.cli", f"selfmodel.run.{entry}"}, project
