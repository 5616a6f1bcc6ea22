"""The registry of model kinds: the runner asks the kind, and never tests its name."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.model_kinds import MODEL_KINDS, model_kind, resolve

ROOT = Path(__file__).resolve().parents[1]


def test_every_kind_names_its_functions():
    assert set(MODEL_KINDS) == {"ffksm", "segmenter", "denoise"}
    for name, kind in MODEL_KINDS.items():
        assert kind.name == name
        assert all(callable(f) for f in (kind.build, kind.evaluate, kind.check, kind.tasks))
    assert [n for n, k in MODEL_KINDS.items() if k.trainable] == ["ffksm", "segmenter"]
    # only the self-model has downstream tasks; the others add no keys and check nothing
    assert MODEL_KINDS["segmenter"].tasks(None, None, None, None) == {}
    assert MODEL_KINDS["denoise"].check(None) is None


def test_an_unknown_kind_is_refused_naming_the_allowed_ones():
    with pytest.raises(ValueError, match="unknown model.kind 'nerf'; allowed: ffksm, segmenter, denoise"):
        model_kind("nerf")


def test_the_runner_has_no_branch_on_a_kind_name():
    files = sorted((ROOT / "selfmodel" / "run").glob("*.py"))
    assert {f.name for f in files} >= {"train.py", "evaluate.py", "common.py"}
    for path in files:
        tree = ast.parse(path.read_text())
        literals = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        assert not literals & set(MODEL_KINDS), path.name


def test_a_kind_is_imported_only_when_its_functions_are_asked_for():
    """The registry names its functions by dotted path: importing it imports no kind's package (so
    ``evaluate.py model=segmenter`` does not import the self-model's), asking for one imports that kind only."""
    code = (
        "import sys\n"
        "from selfmodel.model_kinds import model_kind\n"
        "parts = ('selfmodel.ffksm', 'selfmodel.segment', 'selfmodel.denoise', 'selfmodel.tasks.runners')\n"
        "def loaded():\n"
        "    return sorted({p for p in parts for m in sys.modules if m == p or m.startswith(p + '.')})\n"
        "print(loaded())\n"
        "model_kind('segmenter').evaluate\n"
        "print(loaded())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    before, after = done.stdout.splitlines()
    assert before == "[]"
    assert "'selfmodel.segment'" in after and "selfmodel.ffksm" not in after and "tasks.runners" not in after


def test_a_bad_dotted_path_is_refused():
    with pytest.raises(ValueError, match="'package.module:function'"):
        resolve("selfmodel.model_kinds.no_check")
    with pytest.raises(AttributeError):
        resolve("selfmodel.model_kinds:nothing_here")
