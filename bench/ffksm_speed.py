"""FFKSM training throughput and time-to-accuracy on the default simulated data.

Trains the default self-model (any Hydra overrides can follow) and, every ``--every`` steps, scores a fixed subset
of test poses against the nearest-neighbour baseline on the same poses. Prints rays/s, poses/s and the wall time
at which the test mask MSE first fell below 1.0x and 0.5x the NN baseline. With ``--reference`` it also trains
FFKSM's own network and training render (``kinematic_injection=trunk``, ``train_clamp=none``) for the same time
in the same run, and prints both rows and the ratio of their final errors.

    .venv/bin/python bench/ffksm_speed.py --minutes 9 --subset 200
    .venv/bin/python bench/ffksm_speed.py --minutes 4 --reference
    .venv/bin/python bench/ffksm_speed.py --minutes 3 model.module.field.width=128
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import timedelta as _timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import lightning as L  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from hydra.utils import instantiate  # noqa: E402
from omegaconf import open_dict  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from selfmodel.builders import build_datamodule  # noqa: E402
from selfmodel.ffksm.build import build_ffksm  # noqa: E402
from selfmodel.ffksm.evaluate import nearest_pose_indices, pipeline_masks  # noqa: E402
from selfmodel.metrics.mask import mask_mse  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class TimeToAccuracy(L.Callback):
    """Scores a fixed test subset every ``every`` steps and records when ratios to NN are first reached."""

    def __init__(self, q, gt, nn_mse: float, every: int, thresholds=(1.0, 0.5)) -> None:
        self.q, self.gt, self.nn_mse, self.every = q, gt, nn_mse, every
        self.reached: dict[float, tuple[float, int]] = {}
        self.thresholds = thresholds
        self.history: list[tuple[int, float, float]] = []
        self.start = None
        self.eval_seconds = 0.0

    def on_train_start(self, trainer, module) -> None:
        self.start = time.time()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if step % self.every:
            return
        t0 = time.time()
        module.eval()
        ratio = float(mask_mse(module.render_images(self.q), self.gt).mean()) / self.nn_mse
        module.train()
        self.eval_seconds += time.time() - t0
        train_seconds = time.time() - self.start - self.eval_seconds
        self.history.append((step, train_seconds, ratio))
        for thr in self.thresholds:
            if ratio <= thr and thr not in self.reached:
                self.reached[thr] = (train_seconds, step)


REFERENCE = ["model.module.field.kinematic_injection=trunk", "model.module.renderer.train_clamp=none"]


def train_and_time(overrides: list[str], minutes: float, subset: int, every: int) -> dict:
    """Train the self-model of ``overrides`` for ``minutes`` and return its throughput and time-to-accuracy."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with open_dict(cfg):
        cfg.paths = {"output_dir": str(ROOT / "outputs" / "bench_ffksm"), "cache_dir": str(ROOT / ".cache")}
        cfg.trainer.max_time = None
        cfg.trainer.max_steps = 10**7
        cfg.model.module.decay_steps = cfg.model.module.get("decay_steps", 4000)
    L.seed_everything(cfg.seed)
    dm = build_datamodule(cfg)
    dm.setup()
    module = build_ffksm(cfg, dm)
    train_q, train_masks, _ = pipeline_masks(module, dm.loader("train", 256))
    test = dm.dataset("test")
    items = [test[i] for i in range(min(subset, len(test)))]
    q = torch.stack([it["q"] for it in items])
    gt = torch.stack([it["mask"] for it in items])
    nn_mse = float(mask_mse(train_masks[nearest_pose_indices(train_q, q)].float(), gt).mean())
    tta = TimeToAccuracy(q, gt, nn_mse, every)
    trainer = instantiate(
        cfg.trainer,
        logger=False,
        callbacks=[tta],
        enable_progress_bar=False,
        max_time=_timedelta(minutes=minutes),
        val_check_interval=None,
        limit_val_batches=0,
    )
    t0 = time.time()
    trainer.fit(module, datamodule=dm)
    wall = time.time() - t0 - tta.eval_seconds
    steps = trainer.global_step
    return {
        "steps": steps,
        "wall": wall,
        "rays_s": steps * cfg.data.batch_size * cfg.model.module.rays_per_image / wall,
        "poses_s": steps * cfg.data.batch_size / wall,
        "nn_mse": nn_mse,
        "final": tta.history[-1][2] if tta.history else float("nan"),
        "reached": tta.reached,
        "history": tta.history,
        "n_train": cfg.data.n_train,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=9.0, help="training time budget")
    parser.add_argument("--subset", type=int, default=200, help="test poses scored during training")
    parser.add_argument("--every", type=int, default=250, help="score every N steps")
    parser.add_argument("--reference", action="store_true", help="also train FFKSM's own layout, same budget")
    args, overrides = parser.parse_known_args()

    runs = {"this config": train_and_time(overrides, args.minutes, args.subset, args.every)}
    if args.reference:
        runs["FFKSM layout"] = train_and_time(overrides + REFERENCE, args.minutes, args.subset, args.every)

    first = next(iter(runs.values()))
    table = Table(title=f"FFKSM training on {first['n_train']} poses, {args.subset}-pose test subset")
    for col in ("run", "steps", "train s", "rays/s", "poses/s", "NN MSE", "final / NN", "t(1.0x NN)", "t(0.5x NN)"):
        table.add_column(col, justify="right")

    def when(run: dict, thr: float) -> str:
        hit = run["reached"].get(thr)
        return f"{hit[0]:.0f} s @ {hit[1]}" if hit else "not reached"

    for name, run in runs.items():
        table.add_row(
            name,
            str(run["steps"]),
            f"{run['wall']:.0f}",
            f"{run['rays_s']:,.0f}",
            f"{run['poses_s']:,.1f}",
            f"{run['nn_mse']:.5f}",
            f"{run['final']:.3f}",
            when(run, 1.0),
            when(run, 0.5),
        )
    Console(width=140).print(table)
    if args.reference:
        ours, ref = runs["this config"], runs["FFKSM layout"]
        Console(width=140).print(
            f"final error, this config / FFKSM layout: {ours['final'] / ref['final']:.2f}; "
            f"throughput ratio (rays/s): {ours['rays_s'] / ref['rays_s']:.2f}"
        )
    for name, run in runs.items():
        hist = Table(title=f"{name}: test-subset MSE / NN during training")
        for col in ("step", "train s", "ratio"):
            hist.add_column(col, justify="right")
        for step, sec, ratio in run["history"]:
            hist.add_row(str(step), f"{sec:.0f}", f"{ratio:.3f}")
        Console(width=140).print(hist)


if __name__ == "__main__":
    main()
