"""Issue 14, reproductions 5, 7, 9, 10 and the class: the whole config is checked in one place before any work,
and every refusal is one line naming the full key."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from selfmodel.run.config_check import ConfigError, check_config
from tests.helpers import TINY, compose_config
from tests.test_configs import COMBINATIONS

ROOT = Path(__file__).resolve().parents[2]

REPRODUCTIONS = [
    (["seed=-1"], r"^seed must be an integer in \[0, 4294967295\], got -1$"),
    (["denoise=nlm", "denoise.search_size=abc"], r"^denoise.search_size must be an odd integer >= 1, got 'abc'$"),
    (["noise=blur", "noise.kernel_size=4"], r"^noise.kernel_size must be an odd integer >= 1 or null, got 4$"),
    (["+noise.pp=0.1"], r"^noise.pp is not a setting of NoCorruption \(noise\); allowed: none$"),
    (["background=images"], r"^background.dir must be set \(it has no default\)"),
    (["model.module.lr=0"], r"^model.module.lr must be a number > 0, got 0$"),
    (["noise=sp", "noise.p=1.5"], r"^noise.p must be in \[0, 1\], got 1.5$"),
    (["tasks.run=[trajectory]", "+tasks.trajectory.spiral.centre=[1.0,0.0,0.0]"],
     r"^tasks.trajectory.spiral: target 0 .* from the shoulder; the arm reaches at most 0.2\d\d m$"),
]

# none of these is among the cases: other keys, other groups, other kinds of mistakes
UNSEEN = [
    (["noise=sp", "+noise.pp=0.1"], r"^noise.pp is not a setting of SaltAndPepper \(noise\); allowed: p$"),
    (["denoise=auto", "denoise.gauss.search_size=4"], r"^denoise.gauss.search_size must be an odd integer"),
    (["denoise=auto", "+denoise.gauss.radius=2"], r"^denoise.gauss.radius is not a setting of NLM"),
    (["+model.module.field.depth=3"], r"^model.module.field.depth is not a setting of FFKSMField"),
    (["model.module.renderer.mode=fancy"], r"^model.module.renderer.mode must be one of ffksm, max, nerf"),
    (["model.module.lr_final=-1"], r"^model.module.lr_final must be a number > 0"),
    (["model.module.focus_fraction=2"], r"^model.module.focus_fraction must be in \[0, 1\]"),
    (["data.batch_size=0"], r"^data.batch_size must be an integer >= 1, got 0$"),
    (["data.variant=broken"], r"^data.variant must be one of intact, short_link"),
    (["trainer.max_steps=0"], r"^trainer.max_steps must be an integer >= 1, or -1"),
    (["trainer.max_time=ten"], r'^trainer.max_time must be null or "DD:HH:MM:SS"'),
    (["num_threads=0"], r"^num_threads must be an integer >= 1 or null, got 0$"),
    (["+typo=1"], r"^unknown top-level key 'typo'"),
    (["noise=gauss", "noise.sigma=-3"], r"^noise.sigma must be a number >= 0, got -3$"),
    (["noise=blur", "noise.sigma=abc"], r"^noise.sigma must be a number >= 0, got 'abc'$"),
    (["noise=random", "noise.sp_p=[0.5,0.1]"], r"^noise.sp_p must be a range \[lo, hi\]"),
    (["background=clutter", "background.families=moon"], r"^background.families"),
    (["background=images", "background.dir=/nonexistent/photos"], r"/nonexistent/photos"),
    (["segment=learned", "segment.ckpt_path=/nonexistent.ckpt"], r"^segment.ckpt_path"),
    (["pipeline=ours", "segment.frame_ckpt_path=/nonexistent.ckpt"], r"^segment.frame_ckpt_path /nonexistent.ckpt"),
    (["model=segmenter", "model.module.depth=9"], r"^model.module.depth must be an integer in \[1, 4\], got 9$"),
    (["model=segmenter", "model.module.motion_input=sum"], r"^model.module.motion_input must be one of diff"),
    (["model=segmenter", "+model.module.dropout=0.1"], r"^model.module.dropout is not a setting of SegmenterModule"),
    (["tasks.run=[fly]"], r"^tasks: tasks.run names unknown task"),
    (["tasks.run=[trajectory]", "+tasks.trajectory.steps=0"], r"^tasks.trajectory.steps must be an integer >= 1"),
    (["tasks.run=[trajectory]", "+tasks.trajectory.spiral.radius=0.5"],
     r"^tasks.trajectory.spiral: target \d+ .* the arm reaches at most"),
    (["tasks.run=[damage]", "+tasks.damage.variant=melted"], r"^tasks.damage.variant must be one of"),
    (["tasks.run=[damage]", "+tasks.damage.recover.frames=[0]"], r"^tasks.damage.recover.frames must be a list"),
    (["model=denoise"], r"^model=denoise has nothing to train; use evaluate.py model=denoise$"),
    (["ckpt_path=/nonexistent/last.ckpt"], r"^ckpt_path: checkpoint not found: /nonexistent/last.ckpt$"),
    (["logger=wandb", "logger.wandb.offline=maybe"], r"^logger.wandb.offline must be true, false or auto"),
    (["seed=1.5"], r"^seed must be an integer in \[0, 4294967295\], got 1.5$"),  # named where given, not data.seed
    (["model.module.lr=nan"], r"^model.module.lr must be a number > 0, got nan$"),
    (["data.batch_size=true"], r"^data.batch_size must be an integer >= 1, got True$"),
    (["denoise=wiener", "denoise.reg=foo"], r"^denoise.reg must be one of \['none', 'laplacian'\], got 'foo'$"),
    (["model=segmenter", "model.train_denoise=2"], r"^model.train_denoise must be true, false or a fraction"),
    # the robots' keys (N joints, the virtual frame decided from the data, static parts)
    (["model.module.field.virtual_frame_prior=maybe"],
     r"^model.module.field.virtual_frame_prior must be true, false or auto, got 'maybe'$"),
    (["model.module.field.n_joints=9"], r"^model.module.field.n_joints must be an integer in \[1, 7\] or null"),
    (["model.module.static_threshold=1.5"], r"^model.module.static_threshold must be in \[0, 1\] or null"),
    (["data.resolution=null"], r"^data.resolution must be an integer >= 8, got None$"),  # rendered data needs one
    (["model=segmenter", "model.evaluation.heldout_grid=3"], r"^model.evaluation.heldout_grid must be true or false"),
]


def _ids(value) -> str:
    return " ".join(value) if isinstance(value, list) else ""


@pytest.mark.parametrize("overrides,message", REPRODUCTIONS + UNSEEN, ids=_ids)
def test_a_bad_value_is_refused_in_one_line_naming_the_full_key(tmp_path, overrides, message):
    small = [] if any(o.startswith("model=") for o in overrides) else TINY  # TINY sizes the self-model
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", small + overrides)
    with pytest.raises(ConfigError, match=message) as info:
        check_config(cfg, "train")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "run").exists()  # nothing written


def test_null_passes_a_range_rule_where_the_constructor_takes_none(tmp_path):
    # data.resolution: an integer >= 8 for rendered frames (above), null (the file's) for an npz data set
    cfg = compose_config(tmp_path, tmp_path, ["data=npz", "data.path=frames.npz"])
    assert cfg.data.resolution is None
    check_config(cfg, "train")
    cfg = compose_config(tmp_path, tmp_path, ["data=npz", "data.path=frames.npz", "data.resolution=4"])
    with pytest.raises(ConfigError, match=r"^data.resolution must be an integer >= 8, got 4$"):
        check_config(cfg, "train")


def test_evaluate_of_a_trainable_kind_needs_a_checkpoint(tmp_path):
    cfg = compose_config(tmp_path, tmp_path, TINY)
    with pytest.raises(ConfigError, match=r"^evaluate.py model=ffksm needs ckpt_path=PATH"):
        check_config(cfg, "evaluate")


@pytest.mark.parametrize("overrides", COMBINATIONS, ids=lambda o: " ".join(o) or "defaults")
def test_every_documented_combination_passes(tmp_path, overrides):
    cfg = compose_config(tmp_path, tmp_path, overrides)
    command = "evaluate" if cfg.model.kind == "denoise" else "train"
    if cfg.trainer.accelerator == "gpu" and not torch.cuda.is_available():
        with pytest.raises(ConfigError, match=r"^trainer.accelerator=gpu but no CUDA GPU is available here"):
            check_config(cfg, command)
        return
    check_config(cfg, command)


def _cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *TINY, f"paths.cache_dir={tmp_path / 'cache'}",
         f"hydra.run.dir={tmp_path / 'run'}", *args],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )


def test_the_command_line_gets_one_line_exit_2_and_no_folder(tmp_path):
    res = _cli(tmp_path, "+noise.pp=0.1")  # Hydra's multi-line TypeError with exit 1 before
    assert res.returncode == 2, res.stderr[-2000:]
    last = res.stderr.strip().splitlines()[-1]
    assert last == "error: noise.pp is not a setting of NoCorruption (noise); allowed: none"
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "run" / "config_resolved.yaml").exists()
    assert not (tmp_path / "run" / ".hydra").exists()
