"""FFKSM training throughput and time-to-accuracy on the default simulated data.

Trains the default self-model (any Hydra overrides can follow) and, every ``--every`` steps, scores a fixed subset
of test poses against the nearest-neighbour baseline on the same poses and, where the data has a simulator, the 3-D
body and the end-effector (the tip of the chain, ``selfmodel/ffksm/tip.py``) on the first ``--poses-3d`` of them.
Prints rays/s, poses/s, the test MSE / NN at ``--at`` seconds of training, and the training time at which it first
fell to each of ``--thresholds``; then the curves (MSE / NN, end-effector error and voxel IoU against training
seconds) of every run. With ``--reference`` it also trains FFKSM's own network
and training render (``kinematic_injection=trunk``, ``train_clamp=none``) for the same time in the same run; each
``--option NAME:OVERRIDE[,OVERRIDE...]`` adds a run with those overrides on top (an option of the defaults).
``--threads 1,2`` trains every run at each thread count (the runs take turns, never side by side). The learning
rate decays over ``--minutes`` as in a time-boxed ``python train.py`` (``--steps N``: over N steps, no time limit).

    .venv/bin/python bench/ffksm_speed.py --minutes 10 --threads 1,2 --every 500 --at 30,60,120,300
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
from selfmodel.ffksm.evaluate import (  # noqa: E402
    evaluate_morphology,
    nearest_pose_indices,
    pipeline_masks,
    scoring_occupancy,
)
from selfmodel.ffksm.occupancy import reference_poses  # noqa: E402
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


def score_3d(module, dm, cfg, q: torch.Tensor, ee: torch.Tensor, n: int) -> tuple[float, float]:
    """(end-effector error in metres, voxel IoU) of ``module`` on the first ``n`` of the poses ``q``, as
    ``python train.py`` scores them (its scoring grid, its voxel grid); NaN without a simulator."""
    if n < 1 or not hasattr(dm, "simulator") or not torch.isfinite(ee).all():
        return float("nan"), float("nan")
    grid = scoring_occupancy(cfg, module)
    occupancy = module.occupancy_grid(reference_poses(q, grid.poses), grid.resolution, grid.threshold,
                                      grid.dilation) if grid.enabled else None
    ecfg = cfg.model.evaluation.copy()
    ecfg.n_3d_poses = n
    out, _ = evaluate_morphology(module, dm, q, ee, ecfg, occupancy)
    return out["test/ee_error_m"], out["test/voxel_iou"]


def train_and_time(overrides: list[str], minutes: float | None, subset: int, every: int, at: tuple[float, ...],
                   poses_3d: int = 16) -> dict:
    """Train the self-model of ``overrides`` for ``minutes`` (the config's step limit and decay, as
    ``python train.py``) and return its throughput and its curves of test-subset MSE / NN, end-effector error
    and voxel IoU (on ``poses_3d`` of the poses) against training time."""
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
    ee = dm.split_truth("test")[2][: len(q)]
    nn_mse = float(mask_mse(train_masks[nearest_pose_indices(train_q, q)].float(), gt).mean())
    snaps = Snapshots(every, at)
    trainer = instantiate(
        cfg.trainer,
        logger=False,
        callbacks=[snaps],
        enable_progress_bar=False,
        enable_checkpointing=False,
        max_time=None if minutes is None else _timedelta(minutes=minutes),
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
        ratio = float(mask_mse(module.render_images(q), gt).mean()) / nn_mse
        history.append((step, seconds, ratio, *score_3d(module, dm, cfg, q, ee, poses_3d)))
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
    parser.add_argument("--steps", type=int, default=None,
                        help="a step budget instead (no time limit; the learning rate decays over the steps)")
    parser.add_argument("--subset", type=int, default=200, help="test poses scored at each snapshot")
    parser.add_argument("--poses-3d", type=int, default=16, help="of them, scored in 3-D at each snapshot (0: none)")
    parser.add_argument("--every", type=int, default=250, help="snapshot every N steps")
    parser.add_argument("--at", type=seconds_list, default=[60.0], help="also snapshot at these seconds: 30,60")
    parser.add_argument("--thresholds", type=seconds_list, default=[0.5, 0.35, 0.2],
                        help="MSE / NN targets: 0.5,0.35,0.2")
    parser.add_argument("--threads", type=seconds_list, default=None,
                        help="torch threads, one run of each at each count: 1,2 (default: torch's)")
    parser.add_argument("--reference", action="store_true", help="also train FFKSM's own layout, same budget")
    parser.add_argument("--option", action="append", default=[], metavar="NAME:OVERRIDE[,OVERRIDE...]",
                        help="also train the defaults with these overrides (repeatable)")
    args, overrides = parser.parse_known_args()

    variants = {"this config": overrides}
    if args.reference:
        variants["FFKSM layout"] = overrides + REFERENCE
    for option in args.option:
        name, _, extra = option.partition(":")
        if not extra:
            parser.error(f"--option {option!r}: expected NAME:OVERRIDE[,OVERRIDE...]")
        variants[name] = overrides + extra.split(",")
    budget = [] if args.steps is None else [f"trainer.max_steps={args.steps}"]
    console = Console(width=170)
    for threads in args.threads or [None]:
        if threads is not None:
            torch.set_num_threads(int(threads))
        runs = {name: train_and_time(ovr + budget, None if args.steps else args.minutes, args.subset, args.every,
                                     tuple(args.at), args.poses_3d)
                for name, ovr in variants.items()}
        print_runs(console, runs, args)


def print_runs(console: Console, runs: dict, args) -> None:
    """The summary table of ``runs`` and each one's curves."""
    first = next(iter(runs.values()))
    budget = f"{args.steps} steps" if args.steps else f"{args.minutes:g} min"
    table = Table(title=f"FFKSM training on {first['n_train']} poses, {args.subset}-pose test subset, "
                        f"{budget}, {torch.get_num_threads()} threads")
    cols = ["run", "steps", "s/step", "rays/s", "NN MSE", "final / NN", "end-eff.", "voxel IoU"]
    cols += [f"at {t:g} s" for t in args.at] + [f"t({t:g}x NN)" for t in args.thresholds]
    for col in cols:
        table.add_column(col, justify="right")
    for name, run in runs.items():
        last = run["history"][-1]
        table.add_row(
            name, str(run["steps"]), f"{run['history'][-1][1] / max(1, run['steps']):.3f}", f"{run['rays_s']:,.0f}",
            f"{run['nn_mse']:.5f}", f"{run['final']:.3f}", f"{last[3] * 100:.2f} cm", f"{last[4]:.3f}",
            *[ratio_at(run, t) for t in args.at], *[first_reached(run, t) for t in args.thresholds],
        )
    console.print(table)
    if args.reference:
        ours, ref = runs["this config"], runs["FFKSM layout"]
        console.print(f"final error, this config / FFKSM layout: {ours['final'] / ref['final']:.2f}; "
                      f"throughput ratio (rays/s): {ours['rays_s'] / ref['rays_s']:.2f}")
    for name, run in runs.items():
        hist = Table(title=f"{name}: against training time ({torch.get_num_threads()} threads)")
        for col in ("step", "train s", "MSE / NN", "end-effector", "voxel IoU"):
            hist.add_column(col, justify="right")
        for step, sec, ratio, ee_m, iou in run["history"]:
            hist.add_row(str(step), f"{sec:.0f}", f"{ratio:.3f}", f"{ee_m * 100:.2f} cm", f"{iou:.3f}")
        console.print(hist)


if __name__ == "__main__":
    main()
