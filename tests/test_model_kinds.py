"""The registry of model kinds: the runner asks the kind, and never tests its name."""

import ast
from pathlib import Path

import pytest

from selfmodel.model_kinds import MODEL_KINDS, model_kind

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
    tree = ast.parse((ROOT / "selfmodel" / "runner.py").read_text())
    literals = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not literals & set(MODEL_KINDS)
