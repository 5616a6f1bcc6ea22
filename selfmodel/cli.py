"""Shared body of the entry points: run, print the headline metrics, turn bad input into one clear line."""

from __future__ import annotations

import sys

from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException
from rich.console import Console
from rich.table import Table

HEADLINE = ("test/mask_mse", "test/nn_mask_mse", "test/random_mask_mse", "test/mask_mse_ratio_nn",
            "test/iou", "test/f1", "test/psnr", "test/boundary_f1", "test/chamfer_l2", "test/ee_error_m")


def print_metrics(metrics: dict, out_dir: str) -> None:
    table = Table(title=f"results ({out_dir}/metrics.json)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    keys = [k for k in HEADLINE if k in metrics] or sorted(k for k in metrics if k.startswith("test/"))
    for k in keys:
        table.add_row(k, f"{metrics[k]:.5g}")
    Console().print(table)


USER_ERRORS = (ValueError, FileNotFoundError, OmegaConfBaseException)


def user_error(err: BaseException) -> BaseException | None:
    """The user-facing error behind ``err``: Hydra wraps a constructor's ValueError in an
    InstantiationException; unwrap it so the message names the value, not the call site."""
    seen = err
    while seen is not None:
        if isinstance(seen, USER_ERRORS) and type(seen).__module__.split(".")[0] != "hydra":
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def run_entry(command: str, cfg: DictConfig) -> float | None:
    """Run ``train`` or ``evaluate``; user errors end the process with one line and exit code 2."""
    from hydra.errors import InstantiationException

    from selfmodel import runner

    try:
        metrics = getattr(runner, command)(cfg)
    except (ValueError, FileNotFoundError, OmegaConfBaseException, InstantiationException) as err:
        cause = user_error(err)
        if cause is None:
            raise
        print(f"error: {cause}", file=sys.stderr)
        sys.exit(2)
    print_metrics(metrics, cfg.paths.output_dir)
    value = metrics.get(cfg.get("optimized_metric", "test/mask_mse"))
    return float(value) if isinstance(value, (int, float)) else None
