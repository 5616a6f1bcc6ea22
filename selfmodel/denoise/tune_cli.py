"""``python -m selfmodel.denoise.tune``: fit a denoiser task-aware on simulated frames, score it, save it.

    python -m selfmodel.denoise.tune denoise=wiener noise=blur noise.sigma=2 background=clutter steps=60
    python evaluate.py model=denoise denoise=wiener denoise.tuned_path=tuned/wiener-blur.pt noise=blur

Arguments are ``key=value``. The command's own keys (:data:`OPTIONS`: ``steps``, ``lr``, ``batch_size``,
``frames``, ``test_frames``, ``out``) are taken out; everything else is a Hydra override of the project's
``conf/`` (``denoise=``, ``noise=``, ``background=``, ``data.resolution=``, ``noise.sigma=``, ...). The frames
come from the configured data module (``selfmodel.runner.build_datamodule``): ``frames`` training poses to fit
on and ``test_frames`` held-out test poses to score before and after (PSNR, and the IoU and boundary F1 of
FFKSM's colour-threshold mask against the ground truth). The file is written atomically.
"""

from __future__ import annotations

import inspect
import os
import sys
from pathlib import Path

import torch
from hydra.utils import get_class
from omegaconf import DictConfig, open_dict
from rich.console import Console
from rich.table import Table
from torch import nn

from selfmodel.config_check import check_values
from selfmodel.denoise.tune import save_tuned, tune_denoiser
from selfmodel.metrics.image import colour_threshold_scores, psnr

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
#: The command's own keys and their defaults (``out`` default: tuned/<denoise>-<noise>.pt).
OPTIONS: dict[str, object] = {
    "steps": 50,
    "lr": 0.05,
    "batch_size": 8,
    "frames": 64,
    "test_frames": 64,
    "out": None,
}


def parse_args(argv: list[str]) -> tuple[dict, list[str]]:
    """Split ``key=value`` arguments into the command's options (typed) and Hydra overrides."""
    opts, overrides = dict(OPTIONS), []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise ValueError(f"argument {arg!r} is not key=value (e.g. denoise=nlm steps=50)")
        if key not in OPTIONS:
            overrides.append(arg)
            continue
        if key == "out":
            opts[key] = value
            continue
        kind = type(OPTIONS[key])
        try:
            opts[key] = kind(value)
        except ValueError:
            raise ValueError(f"{key} must be {'an integer' if kind is int else 'a number'}, got {value!r}") from None
        if not opts[key] > 0:
            raise ValueError(f"{key} must be > 0, got {value}")
    return opts, overrides


def compose_config(overrides: list[str], opts: dict) -> DictConfig:
    """The project's config with ``overrides``, the data sized for tuning and no Hydra run state."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    keys = {o.split("=", 1)[0].lstrip("+~") for o in overrides}
    extra = [
        f"data.{k}={v}"
        for k, v in (("n_train", opts["frames"]), ("n_test", opts["test_frames"]), ("n_val", 1), ("progress", False))
        if f"data.{k}" not in keys
    ]
    from hydra.errors import HydraException

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=[*extra, *overrides])
    except HydraException as err:  # e.g. an unknown group option: keep its first line, which names it
        first = str(err).strip().splitlines()[0]
        raise ValueError(f"bad override: {first}") from None
    with open_dict(cfg):
        cfg.paths.output_dir = str(Path.cwd())
        cfg.paths.cache_dir = os.environ.get("SELFMODEL_CACHE", str(Path.cwd() / ".cache"))
    return cfg


def loadable(node: DictConfig) -> bool:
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
    s = colour_threshold_scores(out.clamp(0, 1), mask)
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
    from hydra.utils import instantiate

    from selfmodel.runner import build_datamodule

    opts, overrides = parse_args(argv)
    cfg = compose_config(overrides, opts)
    check_values(cfg)  # issue 14: every value checked, by its full key, before any work
    choices = {o.split("=", 1)[0]: o.split("=", 1)[1] for o in overrides if "=" in o and "." not in o.split("=")[0]}
    if "denoise" not in choices:
        raise ValueError("denoise= is required (e.g. denoise=nlm noise=gauss)")
    name, noise = choices["denoise"], choices.get("noise", "none")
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
    from selfmodel.cli import user_error

    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    try:
        res = run(argv)
    except Exception as err:  # noqa: BLE001 - user errors become one line, the rest propagates
        cause = user_error(err)
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        return 2
    print_report(res)
    return 0


__all__ = ["OPTIONS", "compose_config", "main", "parse_args", "run", "score"]
