"""FFKSM training throughput and time-to-accuracy on the default simulated data.

Trains the default self-model (any Hydra overrides can follow) and, every ``--every`` steps, scores a fixed subset
of test poses against the nearest-neighbour baseline on the same poses. Prints rays/s, poses/s, the test MSE / NN
at ``--at`` seconds of training, and the training time at which it first fell to each of ``--thresholds``; then
the curve (MSE / NN against training seconds) of every run. With ``--reference`` it also trains FFKSM's own network
and training render (``kinematic_injection=trunk``, ``train_clamp=none``) for the same time in the same run; each
``--option NAME:OVERRIDE[,OVERRIDE...]`` adds a run with those overrides on top (an option of the defaults).
``--threads`` sets torch's thread count (the runs take turns, never side by side). The learning rate decays over
``--minutes`` as in a time-boxed ``python train.py``.

    .venv/bin/python bench/ffksm_speed.py --minutes 10 --threads 2 --every 100 --at 30,60
    .venv/bin/python bench/ffksm_speed.py --minutes 4 --reference --option occupancy:model.module.occupancy.enabled=true
    .venv/bin/python bench/ffksm_speed.py --minutes 3 model.module.field.width=128
"""

from __future__ import annotations

import argparse
import copy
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

from selfmodel.base.builders import build_datamodule  # noqa: E402
from selfmodel.ffksm.build import build_ffksm  # noqa: E402
from selfmodel.ffksm.evaluate import nearest_pose_indices, pipeline_masks  # noqa: E402
from selfmodel.metrics.mask import mask_mse  # noqa: E402
from selfmodel.training.lightning_data import TrainingData  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class Snapshots(L.Callback):
    """Keeps a copy of the field every ``every`` steps and at the first step past each of ``at`` seconds, with
    its step and training time. Scoring waits until training is over, so the run's clock (its time limit and the
    learning-rate decay over it) sees only training, as in ``python train.py``."""

    def __init__(self, every: int, at: tuple[float, ...] = ()) -> None:
        self.every, self.at = every, sorted(at)
        self.taken: list[tuple[int, float, dict]] = []
        self.start: float | None = None

    def on_train_start(self, trainer, module) -> None:
        self.start = time.monotonic()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        step, seconds = trainer.global_step, time.monotonic() - self.start
        passed = [t for t in self.at if seconds >= t]
        if step % self.every and not passed:
            return
        self.at = [t for t in self.at if t not in passed]
        self.taken.append((step, seconds, copy.deepcopy(module.field.state_dict())))

    def on_train_end(self, trainer, module) -> None:
        step = trainer.global_step
        if not self.taken or self.taken[-1][0] != step:
            self.taken.append((step, time.monotonic() - self.start, copy.deepcopy(module.field.state_dict())))


REFERENCE = ["model.module.field.kinematic_injection=trunk", "model.module.renderer.train_clamp=none"]


def train_and_time(overrides: list[str], minutes: float, subset: int, every: int, at: tuple[float, ...]) -> dict:
    """Train the self-model of ``overrides`` for ``minutes`` (the config's step limit and decay, as
    ``python train.py``) and return its throughput and its curve of test-subset MSE / NN against training time."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with open_dict(cfg):
        cfg.paths = {"output_dir": str(ROOT / "outputs" / "bench_ffksm"), "cache_dir": str(ROOT / ".cache")}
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
    snaps = Snapshots(every, at)
    trainer = instantiate(
        cfg.trainer,
        logger=False,
        callbacks=[snaps],
        enable_progress_bar=False,
        enable_checkpointing=False,
        max_time=_timedelta(minutes=minutes),
        val_check_interval=None,
        limit_val_batches=0,
    )
    t0 = time.monotonic()
    trainer.fit(module, datamodule=TrainingData(dm))
    wall = time.monotonic() - t0
    module.eval()
    history = []
    for step, seconds, state in snaps.taken:
        module.field.load_state_dict(state)
        history.append((step, seconds, float(mask_mse(module.render_images(q), gt).mean()) / nn_mse))
    steps = trainer.global_step
    return {
        "steps": steps,
        "wall": wall,
        "rays_s": steps * cfg.data.batch_size * cfg.model.module.rays_per_image / snaps.taken[-1][1],
        "poses_s": steps * cfg.data.batch_size / snaps.taken[-1][1],
        "nn_mse": nn_mse,
        "final": history[-1][2],
        "history": history,
        "n_train": cfg.data.n_train,
    }


def ratio_at(run: dict, seconds: float) -> str:
    """MSE / NN of the snapshot at the first step past ``seconds`` of training (its step and time)."""
    after = [h for h in run["history"] if h[1] >= seconds]
    return f"{after[0][2]:.3f} @ {after[0][0]} ({after[0][1]:.1f} s)" if after else "-"


def first_reached(run: dict, threshold: float) -> str:
    hit = next((h for h in run["history"] if h[2] <= threshold), None)
    return f"{hit[1]:.0f} s @ {hit[0]}" if hit else "not reached"


def seconds_list(text: str) -> list[float]:
    """``30,60,120`` as floats (a comma list, so that Hydra overrides after it stay overrides)."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=10.0, help="training time budget (as trainer.max_time)")
    parser.add_argument("--subset", type=int, default=200, help="test poses scored at each snapshot")
    parser.add_argument("--every", type=int, default=250, help="snapshot every N steps")
    parser.add_argument("--at", type=seconds_list, default=[60.0], help="also snapshot at these seconds: 30,60")
    parser.add_argument("--thresholds", type=seconds_list, default=[0.5, 0.35, 0.2],
                        help="MSE / NN targets: 0.5,0.35,0.2")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--reference", action="store_true", help="also train FFKSM's own layout, same budget")
    parser.add_argument("--option", action="append", default=[], metavar="NAME:OVERRIDE[,OVERRIDE...]",
                        help="also train the defaults with these overrides (repeatable)")
    args, overrides = parser.parse_known_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)

    variants = {"this config": overrides}
    if args.reference:
        variants["FFKSM layout"] = overrides + REFERENCE
    for option in args.option:
        name, _, extra = option.partition(":")
        if not extra:
            parser.error(f"--option {option!r}: expected NAME:OVERRIDE[,OVERRIDE...]")
        variants[name] = overrides + extra.split(",")
    runs = {name: train_and_time(ovr, args.minutes, args.subset, args.every, tuple(args.at))
            for name, ovr in variants.items()}

    first = next(iter(runs.values()))
    table = Table(title=f"FFKSM training on {first['n_train']} poses, {args.subset}-pose test subset, "
                        f"{args.minutes:g} min, {torch.get_num_threads()} threads")
    cols = ["run", "steps", "rays/s", "poses/s", "NN MSE", "final / NN"]
    cols += [f"at {t:g} s" for t in args.at] + [f"t({t:g}x NN)" for t in args.thresholds]
    for col in cols:
        table.add_column(col, justify="right")
    for name, run in runs.items():
        table.add_row(
            name, str(run["steps"]), f"{run['rays_s']:,.0f}", f"{run['poses_s']:,.1f}", f"{run['nn_mse']:.5f}",
            f"{run['final']:.3f}", *[ratio_at(run, t) for t in args.at],
            *[first_reached(run, t) for t in args.thresholds],
        )
    console = Console(width=160)
    console.print(table)
    if args.reference:
        ours, ref = runs["this config"], runs["FFKSM layout"]
        console.print(f"final error, this config / FFKSM layout: {ours['final'] / ref['final']:.2f}; "
                      f"throughput ratio (rays/s): {ours['rays_s'] / ref['rays_s']:.2f}")
    for name, run in runs.items():
        hist = Table(title=f"{name}: test-subset MSE / NN against training time")
        for col in ("step", "train s", "MSE / NN"):
            hist.add_column(col, justify="right")
        for step, sec, ratio in run["history"]:
            hist.add_row(str(step), f"{sec:.0f}", f"{ratio:.3f}")
        console.print(hist)


if __name__ == "__main__":
    main()
