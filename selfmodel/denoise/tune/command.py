"""``python -m selfmodel.denoise.tune``: fit a denoiser task-aware on simulated frames, score it, save it.

    python -m selfmodel.denoise.tune denoise=wiener noise=blur noise.sigma=2 background=clutter steps=60
    python evaluate.py model=denoise denoise=wiener denoise.tuned_path=tuned/wiener-blur.pt noise=blur

Every argument is a Hydra override of ``conf/tune.yaml``: the project's ``conf/config.yaml`` plus the
command's own keys ``steps``, ``lr``, ``batch_size``, ``frames``, ``test_frames`` and ``out`` (``denoise=``,
``noise=``, ``background=``, ``data.resolution=``, ``noise.sigma=``, ... as for ``train.py``). The frames come
from the configured data module: ``frames`` training poses to fit on and ``test_frames`` held-out test poses to
score before and after (PSNR, and the IoU and boundary F1 of FFKSM's colour-threshold mask against the ground
truth). The file (:mod:`selfmodel.denoise.tuned_file`) is written atomically. A bad argument is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import torch
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, open_dict
from rich.console import Console
from rich.table import Table
from torch import nn

from selfmodel.base.builders import build_datamodule
from selfmodel.base.commands import compose_command, positive_option, run_command
from selfmodel.base.locations import cache_root
from selfmodel.config.combinations import check_image_fit
from selfmodel.config.values import check_values, resolved_tree
from selfmodel.denoise.tune.loss import tune_denoiser
from selfmodel.denoise.tuned_file import save_tuned
from selfmodel.metrics.image import mask_scores, psnr
from selfmodel.segment.color import color_threshold_mask

#: The command's own keys (conf/tune.yaml) and their types; ``out`` is a path or null.
OPTIONS: dict[str, type] = {"steps": int, "lr": float, "batch_size": int, "frames": int, "test_frames": int}


def compose_config(argv: list[str]) -> tuple[DictConfig, dict, dict[str, str]]:
    """``conf/tune.yaml`` with the overrides ``argv``: the config (paths set, no Hydra run state), the checked
    options, and the group choices (``denoise``, ``noise``, ...)."""
    return checked_options(*compose_command("tune", argv))


def checked_options(cfg: DictConfig, choices: dict) -> tuple[DictConfig, dict, dict[str, str]]:
    """The composed ``conf/tune.yaml`` with its paths set, the command's own options checked, and the choices."""
    choices = {k: str(v) for k, v in choices.items() if v is not None}
    opts = {k: positive_option(cfg, k, kind) for k, kind in OPTIONS.items()}
    opts["out"] = None if cfg.get("out") is None else str(cfg.out)
    with open_dict(cfg):
        cfg.paths.output_dir = str(Path.cwd())
        cfg.paths.cache_dir = cache_root(Path.cwd() / ".cache")
    return cfg, opts, choices


def loadable(node: DictConfig | None) -> bool:
    """Whether the denoise node's class takes ``tuned_path`` (so a config can load the file)."""
    target = node.get("_target_") if node is not None else None
    return target is not None and "tuned_path" in inspect.signature(get_class(target)).parameters


def frames(dm, split: str, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(image, clean, mask) stacks of the first ``n`` samples of ``split`` (corrupted as configured)."""
    ds = dm.dataset(split)
    items = [ds[i] for i in range(min(n, len(ds)))]
    return tuple(torch.stack([it[k] for it in items]) for k in ("image", "clean", "mask"))


@torch.no_grad()
def score(denoiser: nn.Module | None, noisy, clean, mask, batch_size: int = 16) -> dict[str, float]:
    """Mean PSNR (over frames that differ from the clean one) and the colour-threshold mask's IoU (whole set)
    and boundary F1 (mean over frames) of ``denoiser(noisy)`` (None: the noisy input)."""
    if denoiser is None:
        out = noisy
    else:
        out = torch.cat([denoiser(noisy[i : i + batch_size]) for i in range(0, len(noisy), batch_size)])
    s = mask_scores(color_threshold_mask(out.clamp(0, 1)), mask)
    p = psnr(out, clean)
    p = p[torch.isfinite(p)]  # an untouched clean frame (noise=random) has infinite PSNR
    mean_psnr = float(p.mean()) if p.numel() else float("inf")
    return {"psnr": mean_psnr, "iou": float(s["iou"]), "boundary_f1": float(s["boundary_f1"])}


def _params(denoiser: nn.Module) -> dict[str, float]:
    """Scalar tunable parameters by readable name (``log_k`` reported as ``k = exp(log_k)``)."""
    out = {}
    for n, p in denoiser.named_parameters():
        if not (p.requires_grad and p.numel() == 1):
            continue
        head, _, leaf = n.rpartition(".")
        if leaf.startswith("log_"):
            out[(head + "." if head else "") + leaf[4:]] = float(p.detach().exp())
        else:
            out[n] = float(p.detach())
    return out


def run(argv: list[str]) -> dict:
    """Tune as the arguments say; returns what was saved (``path``, ``before``, ``after``, ``params``)."""
    return run_config(*compose_config(argv), overrides=argv)


def run_config(cfg: DictConfig, opts: dict, choices: dict[str, str], overrides: list[str]) -> dict:
    """Tune as the composed config says (see :func:`run`)."""
    # every value checked, by its full key, before any work (the command's own keys are known)
    check_image_fit(resolved_tree(cfg), check_values(cfg, extra_top_level={*OPTIONS, "out"}))
    name, noise = choices.get("denoise", "none"), choices.get("noise", "none")
    if name == "none":
        raise ValueError("denoise= is required (e.g. denoise=nlm noise=gauss)")
    if not loadable(cfg.get("denoise")):
        raise ValueError(f"denoise={name} cannot load tuned parameters (its class takes no tuned_path)")
    dm = build_datamodule(cfg)
    dm.setup()
    train, test = frames(dm, "train", opts["frames"]), frames(dm, "test", opts["test_frames"])
    denoiser: nn.Module = instantiate(cfg.denoise)
    start = _params(denoiser)
    rows = {"noisy": score(None, *test), "before": score(denoiser, *test)}
    result = tune_denoiser(
        denoiser, *train, steps=opts["steps"], lr=opts["lr"], batch_size=opts["batch_size"],
        generator=torch.Generator().manual_seed(int(cfg.seed)),
    )
    rows["after"] = score(denoiser, *test)
    out = Path(opts["out"] or f"tuned/{name}-{noise}.pt")
    meta = {
        "denoise": name,
        "overrides": list(overrides),
        "options": {k: v for k, v in opts.items() if k != "out"},
        "params_before": start,
        "params_after": _params(denoiser),
        "test": rows,
    }
    save_tuned(out, denoiser, result, meta)
    return {"path": str(out), **meta, "loss_before": result.loss_before, "loss_after": result.loss_after}


def print_report(res: dict) -> None:
    con = Console()
    t = Table(title=f"denoise={res['denoise']} tuned on {res['options']['frames']} frames, "
                    f"{res['options']['steps']} steps; scored on {res['options']['test_frames']} test frames")
    for col in ("", "PSNR", "IoU", "boundary F1"):
        t.add_column(col, justify="right")
    for row, label in (("noisy", "input"), ("before", "as configured"), ("after", "tuned")):
        r = res["test"][row]
        t.add_row(label, f"{r['psnr']:.2f}", f"{r['iou']:.4f}", f"{r['boundary_f1']:.4f}")
    con.print(t)
    for k, v in res["params_after"].items():
        con.print(f"{k}: {res['params_before'].get(k, float('nan')):.4g} -> {v:.4g}")
    con.print(f"training loss {res['loss_before']:.4f} -> {res['loss_after']:.4f}; wrote {res['path']}")
    con.print(f"use it: denoise={res['denoise']} denoise.tuned_path={res['path']}")


def main(argv: list[str] | None = None) -> int:
    """The command: tune, print the report; 2 with one line on a user error."""
    argv = list(sys.argv[1:] if argv is None else argv)

    def tune(cfg: DictConfig, choices: dict) -> int:
        print_report(run_config(*checked_options(cfg, choices), overrides=argv))
        return 0

    return run_command("tune", tune, argv, usage=__doc__ or "")


__all__ = ["OPTIONS", "compose_config", "main", "run", "score"]
