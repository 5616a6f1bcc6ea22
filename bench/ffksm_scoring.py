"""How fast a trained self-model is scored on the test split, and whether the fast paths change the scores.

Loads a checkpoint of ``python train.py`` (any Hydra overrides of the run can follow), renders every test pose
with each rendering path in the same process and thread count, and prints one table: seconds, poses/s, field
points evaluated per pose, test mask MSE (and its ratio to the nearest-neighbour baseline), and the largest
per-pixel difference from the reference path (coarse to fine without a grid, the scoring path before the
occupancy grid). The paths take turns batch by batch, so a change of the machine's load hits them alike; the
grid's build time (and its field points) are counted in its rows. A second table times the other parts of
``evaluate_ffksm`` (training masks for the NN baseline, test frames, 3-D morphology).

    .venv/bin/python bench/ffksm_scoring.py --ckpt outputs/ffksm/RUN/checkpoints/last.ckpt
    .venv/bin/python bench/ffksm_scoring.py --ckpt PATH --poses 500 --full --grids 24,1e-3,1 32,1e-3,1
    .venv/bin/python bench/ffksm_scoring.py --ckpt PATH --threads 2 --whole

``--whole`` times the scoring stage exactly as ``train.py`` runs it after training (``evaluate_ffksm`` on every
test pose, pictures included; its ``time/score_s``): the self-model's memo first holds the training split's masks,
as it does after a run that saw every training frame, outside the clock. It prints wall, user and system seconds
of each part.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import open_dict  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from selfmodel.base.builders import build_datamodule  # noqa: E402
from selfmodel.base.locations import cache_root  # noqa: E402
from selfmodel.ffksm import evaluate as ffksm_evaluate  # noqa: E402
from selfmodel.ffksm import figures  # noqa: E402
from selfmodel.ffksm.build import build_ffksm  # noqa: E402
from selfmodel.ffksm.evaluate import (  # noqa: E402
    evaluate_ffksm,
    evaluate_morphology,
    nearest_pose_indices,
    pipeline_masks,
)
from selfmodel.ffksm.occupancy import reference_poses  # noqa: E402
from selfmodel.metrics.mask import mask_mse  # noqa: E402
from selfmodel.training.checkpoints import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class PointCounter:
    """Counts the points the field is evaluated at: batched calls (a forward pre-hook) and the flat per-point
    calls of empty-space skipping (``forward_points``, wrapped)."""

    def __init__(self, field: torch.nn.Module) -> None:
        self.points = 0
        field.register_forward_pre_hook(self._count)
        flat = field.forward_points

        def counted(frame_points, pose, q):
            self.points += int(frame_points.shape[0])
            return flat(frame_points, pose, q)

        field.forward_points = counted

    def _count(self, _module, args) -> None:
        self.points += int(args[0].shape[0] * args[0].shape[1])


class StageClock:
    """Wall, user and system seconds spent inside named functions (wrapped in place while timing)."""

    def __init__(self) -> None:
        self.rows: dict[str, list[float]] = {}

    @contextmanager
    def span(self, name: str):
        r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        try:
            yield
        finally:
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            row = self.rows.setdefault(name, [0.0, 0.0, 0.0])
            row[0] += time.perf_counter() - w0
            row[1] += r1.ru_utime - r0.ru_utime
            row[2] += r1.ru_stime - r0.ru_stime

    def wrap(self, owner, attr: str, name: str) -> None:
        inner = getattr(owner, attr)

        def timed(*a, **kw):
            with self.span(name):
                return inner(*a, **kw)

        setattr(owner, attr, timed)


def score_whole(module, dm, cfg) -> None:
    """``evaluate_ffksm`` as train.py calls it, memo filled first; a table of its parts."""
    pipeline_masks(module, dm.loader("train", batch_size=256), training_split=True)  # as training leaves it
    clock = StageClock()
    clock.wrap(module, "occupancy_grid", "occupancy grid (scoring)")
    clock.wrap(module, "render_images", "render the test poses")
    clock.wrap(ffksm_evaluate, "training_masks", "NN baseline: training masks (memo)")
    clock.wrap(ffksm_evaluate, "evaluate_morphology", "3-D scores")
    for fig in ("mask_grid", "body_scatter", "training_curves"):
        clock.wrap(figures, fig, "pictures")
    with tempfile.TemporaryDirectory() as out, clock.span("whole scoring stage (time/score_s)"):
        metrics = evaluate_ffksm(module, dm, Path(out), cfg)
    table = Table(title=f"evaluate_ffksm on {metrics['test/n_poses']} test poses, {torch.get_num_threads()} "
                        f"threads, load average {os.getloadavg()[0]:.1f} at the end")
    for col in ("part", "wall s", "user s", "system s"):
        table.add_column(col, justify="right" if col != "part" else "left")
    whole = clock.rows.pop("whole scoring stage (time/score_s)")
    rest = [whole[k] - sum(r[k] for r in clock.rows.values()) for k in range(3)]
    for name, row in [*clock.rows.items(), ("the rest (baselines, metrics, ...)", rest),
                      ("**whole stage**", whole)]:
        table.add_row(name, *(f"{v:.2f}" for v in row))
    Console(width=160).print(table)
    print(f"test/mask_mse_ratio_nn {metrics['test/mask_mse_ratio_nn']:.4f}  test/iou {metrics['test/iou']:.4f}  "
          f"test/voxel_iou {metrics['test/voxel_iou']:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ckpt", required=True, help="an FFKSM checkpoint (train.py's last.ckpt)")
    parser.add_argument("--poses", type=int, default=0, help="score the first N test poses (0: all)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--full", action="store_true", help="also render every pixel (no coarse-to-fine)")
    parser.add_argument("--grids", nargs="*", default=None,
                        help="grid settings RESOLUTION,THRESHOLD,DILATION to compare (default: the config's)")
    parser.add_argument("--parts", action="store_true", help="also time the other parts of evaluate_ffksm")
    parser.add_argument("--nn", action="store_true", help="also make every training mask for MSE / NN")
    parser.add_argument("--whole", action="store_true",
                        help="only time the whole scoring stage as train.py runs it, part by part")
    args, overrides = parser.parse_known_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with open_dict(cfg):
        cfg.paths = {"output_dir": str(ROOT / "outputs" / "bench_scoring"),
                     "cache_dir": cache_root(ROOT / ".cache")}
    dm = build_datamodule(cfg)
    dm.setup()
    module = build_ffksm(cfg, dm, trained=load_checkpoint(args.ckpt, "ffksm"))
    module.eval()
    if args.whole:
        score_whole(module, dm, cfg)
        return
    counter = PointCounter(module.field)
    parts: list[tuple[str, float]] = []

    t0 = time.perf_counter()
    qs, gts, ees = [], [], []
    for b in dm.test_dataloader():
        qs.append(b["q"])
        gts.append(b["mask"])
        ees.append(b["ee"])
    q, gt, ee = torch.cat(qs), torch.cat(gts), torch.cat(ees)
    parts.append(("test frames (loader)", time.perf_counter() - t0))
    if args.poses:
        q, gt, ee = q[: args.poses], gt[: args.poses], ee[: args.poses]
    nn_mse = float("nan")
    if args.nn or args.parts:
        t0 = time.perf_counter()
        train_q, train_masks, _ = pipeline_masks(module, dm.loader("train", batch_size=256))
        parts.append(("training masks (NN baseline, no memo)", time.perf_counter() - t0))
        nn_mse = float(mask_mse(train_masks[nearest_pose_indices(train_q, q)].float(), gt).mean())
    batch = int(dm.eval_batch_size)
    ecfg = cfg.model.evaluation
    grid_cfg = cfg.model.module.occupancy.scoring

    # Every path renders every batch in turn (interleaved), so a change of load hits all of them alike.
    paths: list[dict] = []
    if args.full:
        paths.append({"name": "every pixel, every sample", "kw": {"coarse_to_fine": False}})
    paths.append({"name": "coarse to fine", "kw": {"coarse_to_fine": True}})
    settings = args.grids or [f"{grid_cfg.resolution},{grid_cfg.threshold},{grid_cfg.dilation}"]
    q_ref = reference_poses(q, int(grid_cfg.poses))
    for spec in settings:
        res, thr, dil = spec.split(",")
        counter.points = 0
        t = time.perf_counter()
        grid = module.occupancy_grid(q_ref, int(res), float(thr), int(dil))
        paths.append({"name": f"coarse to fine + grid {res}^3, thr {thr}, dil {dil}",
                      "kw": {"coarse_to_fine": True, "occupancy": grid}, "grid": grid,
                      "build": time.perf_counter() - t, "build_points": counter.points})
    for path in paths:
        path.update(seconds=path.get("build", 0.0), points=path.get("build_points", 0), preds=[])
    for i in range(0, len(q), batch):
        for path in paths:
            counter.points = 0
            t = time.perf_counter()
            path["preds"].append(module.render_images(q[i : i + batch], **path["kw"]))
            path["seconds"] += time.perf_counter() - t
            path["points"] += counter.points
        if i // batch % 10 == 0:
            print(f"{i + batch} poses: " + ", ".join(f"{p['seconds']:.0f} s" for p in paths), flush=True)
    ref = torch.cat(next(p for p in paths if p["name"] == "coarse to fine")["preds"])

    threads = torch.get_num_threads()
    load = os.getloadavg()[0]
    table = Table(title=f"Scoring {len(q)} test poses ({gt.shape[-1]}x{gt.shape[-2]}), {threads} threads, "
                        f"load average {load:.1f} at the end")
    for col in ("path", "seconds", "of which grid", "poses/s", "field points / pose", "grid occupied",
                "test mask MSE", "MSE / NN", "max |diff| vs before", "pixels flipped at 0.5"):
        table.add_column(col, justify="right")
    for path in paths:
        pred, grid, sec = torch.cat(path["preds"]), path.get("grid"), path["seconds"]
        mse = float(mask_mse(pred, gt).mean())
        flipped = int(((pred >= 0.5) != (ref >= 0.5)).sum())
        table.add_row(path["name"], f"{sec:.1f}", f"{path['build']:.1f}" if grid is not None else "-",
                      f"{len(q) / sec:.0f}", f"{path['points'] / len(q):,.0f}",
                      f"{grid.fraction:.1%}" if grid is not None else "-", f"{mse:.6f}", f"{mse / nn_mse:.4f}",
                      f"{float((pred - ref).abs().max()):.2e}", str(flipped))
    Console(width=160).print(table)

    if args.parts:
        t0 = time.perf_counter()
        evaluate_morphology(module, dm, q, ee, ecfg)
        parts.append((f"3-D morphology ({int(ecfg.n_3d_poses)} poses)", time.perf_counter() - t0))
        pt = Table(title="The other parts of evaluate_ffksm")
        pt.add_column("part")
        pt.add_column("seconds", justify="right")
        for name, sec in parts:
            pt.add_row(name, f"{sec:.1f}")
        Console(width=160).print(pt)


if __name__ == "__main__":
    main()
