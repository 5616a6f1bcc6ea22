"""The tasks' command: run a task on a checkpoint written by ``train.py``.

    python -m selfmodel.tasks task=trajectory ckpt_path=RUN/checkpoints/last.ckpt [key=value ...]
    python -m selfmodel.tasks task=damage ckpt_path=RUN/checkpoints/last.ckpt variant=short_link [key=value ...]

The arguments are Hydra overrides of ``conf/task_command.yaml``, whose ``task`` group is ``conf/task/`` (keys as
named there: ``spiral.radius=0.04``, ``recover.frames=[10,100]``); ``out_dir=`` (default: the checkpoint's run
directory) and ``cache_dir=`` (default: the checkpoint's own render cache) too. A bad argument is one line and
exit code 2 (:mod:`selfmodel.base.commands`).
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from selfmodel.base.commands import run_command
from selfmodel.ffksm.build import build_ffksm
from selfmodel.tasks.runners import datamodule_for, run_task
from selfmodel.tasks.settings import TASKS
from selfmodel.training.checkpoints import checkpoint_config, load_checkpoint


def load_checkpoint_config(ckpt_path: str | Path) -> tuple[dict, DictConfig]:
    ckpt = load_checkpoint(ckpt_path, "ffksm")
    return ckpt, OmegaConf.create(checkpoint_config(ckpt))


def default_out_dir(ckpt_path: str | Path) -> Path:
    p = Path(ckpt_path).resolve().parent
    return p.parent if p.name == "checkpoints" else p


USAGE = f"python -m selfmodel.tasks task={'|'.join(TASKS)} ckpt_path=PATH [key=value ...]  (docs/tasks.md)"


def run_from_config(cfg: DictConfig, choices: dict) -> int:
    """Run the task ``choices["task"]`` configured by ``cfg`` (``conf/task_command.yaml`` composed); prints its
    metrics and where they went."""
    task = choices["task"]
    if task not in TASKS:
        raise ValueError(f"task={task} is not a task; allowed: {', '.join(TASKS)}")
    if cfg.ckpt_path is None:
        raise ValueError(f"task {task} needs ckpt_path=PATH (a checkpoint written by train.py)")
    metrics, out = _run_from_checkpoint(task, cfg)
    print("\n".join(f"{k}: {v}" for k, v in metrics.items()))
    print(f"written: {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m selfmodel.tasks``; ``argv`` (default ``sys.argv[1:]``) holds the overrides."""
    return run_command("task_command", run_from_config, argv, usage=USAGE)


def _run_from_checkpoint(task: str, cfg: DictConfig) -> tuple[dict, Path]:
    ckpt, run_cfg = load_checkpoint_config(cfg.ckpt_path)
    out_dir = Path(cfg.out_dir) if cfg.out_dir else default_out_dir(cfg.ckpt_path)
    dm = datamodule_for(run_cfg, str(run_cfg.data.variant), 1, 1, 1, cfg.cache_dir)
    model = build_ffksm(run_cfg, dm, trained=ckpt).eval()
    return run_task(task, model, run_cfg, cfg, out_dir, simulator=dm.simulator)


