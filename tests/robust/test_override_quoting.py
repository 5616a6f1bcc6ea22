"""An override Hydra's grammar cannot read unquoted (a non-ASCII path, other characters it never reads bare) is
one line that names the character and gives the word quoted, ready to paste; the quoted form then works."""

import subprocess
import sys
from pathlib import Path

import pytest

from selfmodel.base.commands import run_command
from selfmodel.config.preflight import check_overrides

ROOT = Path(__file__).resolve().parents[2]

CASES = [
    # the case, then characters it does not list
    ("background.dir=/tmp/фото", "ф", """'background.dir="/tmp/фото"'"""),
    ("data.path=/data/été.npz", "é", """'data.path="/data/été.npz"'"""),
    ("paths.cache_dir=~/renders", "~", """'paths.cache_dir="~/renders"'"""),
    ("background.dir=/photos/#1", "#", """'background.dir="/photos/#1"'"""),
    ("background.dir=/photos/a&b", "&", """'background.dir="/photos/a&b"'"""),
    ('data.path=/tmp/say"hi".npz', '"', """'data.path='"'"'/tmp/say"hi".npz'"'"''"""),
]


@pytest.mark.parametrize(("word", "char", "quoted"), CASES, ids=[c[0] for c in CASES])
def test_an_unreadable_override_says_how_to_quote_it(word, char, quoted):
    line = check_overrides("config", ["background=images", word])
    assert line is not None and "\n" not in line
    assert f"cannot read the override {word!r}" in line
    assert f"{char!r}" in line and f"quote the value: {quoted}" in line, line


def test_a_structural_character_gets_the_quoted_form_too():
    line = check_overrides("config", ["background=images", "background.dir=/tmp/a(b)"])
    assert line is not None and """quote the value: 'background.dir="/tmp/a(b)"'""" in line, line


def test_the_quoted_form_composes_and_the_value_is_the_path(tmp_path):
    folder = tmp_path / "фото"
    folder.mkdir()
    assert check_overrides("config", ["background=images", f'background.dir="{folder}"']) is None


def test_python_m_commands_give_the_same_line(capsys):
    code = run_command("config", lambda cfg, choices: 0, ["background=images", "background.dir=/tmp/фото"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0
    assert """quote the value: 'background.dir="/tmp/фото"'""" in err


def test_train_py_exits_2_with_the_quoting_line(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "train.py"), "background=images", "background.dir=/tmp/фото",
                          f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=tmp_path,
                         timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cannot read the override 'background.dir=/tmp/фото'")
    assert """quote the value: 'background.dir="/tmp/фото"'""" in last
    assert not (tmp_path / "run").exists()
