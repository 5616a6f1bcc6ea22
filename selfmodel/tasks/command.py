"""The tasks' command: run a task on a checkpoint written by ``train.py``.

    python -m selfmodel.tasks trajectory ckpt_path=RUN/checkpoints/last.ckpt [key=value ...]
    python -m selfmodel.tasks damage ckpt_path=RUN/checkpoints/last.ckpt variant=short_link [key=value ...]

``key=value`` overrides ``conf/task/<task>.yaml`` (dotted keys, e.g. ``spiral.radius=0.04``,
``recover.frames=[10,100]``); ``out_dir=`` (default: the checkpoint's run directory) and ``cache_dir=`` (default:
the checkpoint's own render cache) are accepted too.
"""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from selfmodel.checkpoints import checkpoint_config, load_checkpoint
from selfmodel.ffksm.build import build_ffksm
from selfmodel.tasks.runners import datamodule_for, run_task
from selfmodel.tasks.settings import TASKS, task_config


def load_checkpoint_config(ckpt_path: str | Path) -> tuple[dict, DictConfig]:
    ckpt = load_checkpoint(ckpt_path, "ffksm")
    return ckpt, OmegaConf.create(checkpoint_config(ckpt))


def default_out_dir(ckpt_path: str | Path) -> Path:
    p = Path(ckpt_path).resolve().parent
    return p.parent if p.name == "checkpoints" else p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if not argv or argv[0] not in TASKS:
            raise ValueError(f"usage: python -m selfmodel.tasks {{{'|'.join(TASKS)}}} ckpt_path=PATH [key=value ...]"
                             f"; got {argv[:1]}")
        task, cfg = argv[0], task_config(argv[0], argv[1:])
        if cfg.ckpt_path is None:
            raise ValueError(f"task {task} needs ckpt_path=PATH (a checkpoint written by train.py)")
        metrics, out = _run_from_checkpoint(task, cfg)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(f"{k}: {v}" for k, v in metrics.items()))
    print(f"written: {out}")
    return 0


def _run_from_checkpoint(task: str, cfg: DictConfig) -> tuple[dict, Path]:
    ckpt, run_cfg = load_checkpoint_config(cfg.ckpt_path)
    out_dir = Path(cfg.out_dir) if cfg.out_dir else default_out_dir(cfg.ckpt_path)
    dm = datamodule_for(run_cfg, str(run_cfg.data.variant), 1, 1, 1, cfg.cache_dir)
    model = build_ffksm(run_cfg, dm, trained=ckpt).eval()
    return run_task(task, model, run_cfg, cfg, out_dir, simulator=dm.simulator)


