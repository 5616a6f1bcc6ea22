"""How fast one labelled folder is scored by ``evaluate.py model=segmenter``, stage by stage, before and after.

    .venv/bin/python bench/segmenter_scoring.py --folder DIR --threads 1 --baseline /path/to/older/checkout

Times what ``python evaluate.py model=segmenter ckpt_path=CKPT data=labelled data.path=DIR`` spends, at
``--threads`` torch threads (OMP_NUM_THREADS too), and prints one table, wall and CPU seconds:

- python and the imports of the entry point (``import selfmodel.run.cli``), in a fresh process;
- reading the folder (``read_labelled``: decoding and checking every PNG) and iterating the test loader;
- the network over every frame: the trained :class:`SegmenterNet` in batches of ``data.eval_batch_size`` (the
  path before) against its inference form (:mod:`selfmodel.segment.inference`) at each ``--chunks``, taking
  turns batch by batch in this process, so a change of the machine's load hits them alike; with the largest
  logit difference and the number of pixels whose mask flips;
- the scores: torchmetrics' IoU and F1 (over the folder, then again over each family's frames)
  against per-frame confusion counts summed per family (:mod:`selfmodel.metrics.mask`), on the same masks;
- the whole command as a user runs it, in this checkout and, with ``--baseline``, in another one (e.g. main
  before the change), alternating, ``--repeats`` times each; then the largest difference between the
  ``test/...`` metrics the two wrote, and how many of ``segmentation.csv`` and the picture grids are the same
  bytes. ``--scoring-threads`` sets this checkout's ``model.evaluation.num_threads`` (the network's thread count
  while scoring; the config's null is the run's ``num_threads``) and adds a row of the inference form at that
  count.

Prints timings; never asserts them. On a shared machine read the CPU seconds and the ratios of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from torchmetrics.classification import BinaryF1Score, BinaryJaccardIndex  # noqa: E402

from selfmodel.data.labelled import LabelledDataModule, read_labelled  # noqa: E402
from selfmodel.metrics.mask import confusion_counts, iou_f1  # noqa: E402
from selfmodel.segment.inference import InferenceSegmenterNet  # noqa: E402
from selfmodel.segment.learned import load_segmenter_net  # noqa: E402
from selfmodel.segment.net import logits_to_mask  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class Clock:
    """Wall and CPU seconds (this process) of the blocks timed with it, summed."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def __enter__(self) -> Clock:
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c


def run_child(cmd: list[str], cwd: Path, threads: int) -> tuple[float, float, str]:
    """Wall and CPU seconds (user + system, of the child) of ``cmd`` run in ``cwd``; and its output."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} in {cwd} failed:\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def command(folder: str, ckpt: str, threads: int, out: Path, scoring: str | None = None) -> list[str]:
    """The user's command; ``scoring``: ``model.evaluation.num_threads`` (None: not passed, the checkout's default;
    a checkout before that key existed scores at ``num_threads``)."""
    extra = [] if scoring is None else [f"model.evaluation.num_threads={scoring}"]
    return [sys.executable, "evaluate.py", "model=segmenter", f"ckpt_path={ckpt}", "data=labelled",
            f"data.path={folder}", f"num_threads={threads}", "data.progress=false", f"hydra.run.dir={out}", *extra]


def metric_diff(a: Path, b: Path) -> str:
    """How the ``test/...`` metrics of two metrics.json files differ, in words."""
    ma, mb = json.loads(a.read_text()), json.loads(b.read_text())
    keys = sorted(k for k in ma if k.startswith("test/"))
    if keys != sorted(k for k in mb if k.startswith("test/")):
        return "the two runs wrote different metric keys"
    same = sum(ma[k] == mb[k] for k in keys)
    worst = max(abs(ma[k] - mb[k]) for k in keys)
    files = sorted(p.name for p in a.parent.glob("segmentation*") if p.suffix in (".csv", ".png"))
    equal = sum((b.parent / f).is_file() and (a.parent / f).read_bytes() == (b.parent / f).read_bytes() for f in files)
    return (f"{len(keys)} test/ metrics: {same} bit-identical, largest |difference| {worst:.3g}; "
            f"{equal} of {len(files)} tables and picture grids byte-identical")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--folder", required=True, help="a labelled folder (frames/, masks/, joints.csv)")
    parser.add_argument("--ckpt", default="selfmodel/segment/weights/segmenter.ckpt", help="segmenter checkpoint")
    parser.add_argument("--threads", type=int, default=1, help="torch threads here and in the commands")
    parser.add_argument("--chunks", default="4,8,16,32", help="frames per call of the inference form to time")
    parser.add_argument("--batch", type=int, default=32, help="loader batch (data.eval_batch_size)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of the whole command per checkout")
    parser.add_argument("--baseline", default=None, help="another checkout to run the same command in")
    parser.add_argument("--scoring-threads", default=None,
                        help="model.evaluation.num_threads of this checkout's command and of a second "
                             "inference-form row (default: --threads; 'config': the config's own, null, which is "
                             "--threads); the baseline scores at --threads")
    args = parser.parse_args()
    scoring = str(args.threads) if args.scoring_threads is None else args.scoring_threads
    scoring_arg = None if scoring == "config" else scoring
    scoring_n = args.threads if scoring == "config" else int(scoring)
    torch.set_num_threads(args.threads)
    folder = str(Path(args.folder).resolve())
    ckpt = str((ROOT / args.ckpt).resolve()) if not Path(args.ckpt).is_absolute() else args.ckpt
    load_start = os.getloadavg()[0]
    rows: list[tuple[str, Clock | None, Clock | tuple[float, float] | None, str]] = []

    def child(tree: Path, cmd: list[str]) -> Clock:
        c = Clock()
        c.wall, c.cpu, _ = run_child(cmd, tree, args.threads)
        return c

    trees = {"after": ROOT, "before": Path(args.baseline).resolve() if args.baseline else None}
    imports = {k: child(t, [sys.executable, "-c", "import selfmodel.run.cli"]) for k, t in trees.items() if t}
    rows.append(("python + imports (import selfmodel.run.cli)", imports.get("before"), imports["after"], ""))

    read = Clock()
    with read:
        labelled = read_labelled(folder)
    rows.append((f"read the folder ({len(labelled)} frames, read_labelled)", None, read, ""))
    dm = LabelledDataModule(folder, eval_batch_size=args.batch, progress=False)
    dm.setup()
    loading = Clock()
    with loading:
        batches = list(dm.test_dataloader())
    rows.append((f"test loader (batches of {args.batch})", None, loading, ""))

    net = load_segmenter_net(ckpt)
    chunks = [int(c) for c in args.chunks.split(",") if c]
    fast = {c: InferenceSegmenterNet(net, c) for c in chunks}
    clocks = {"ref": Clock(), **{c: Clock() for c in chunks}}
    masks: dict = {k: [] for k in clocks}
    diff = {c: 0.0 for c in chunks}
    with torch.no_grad():
        for batch in batches:  # the paths take turns, batch by batch
            image = batch["image"]
            with clocks["ref"]:
                ref = net(image)
            masks["ref"].append(logits_to_mask(ref))
            for c in chunks:
                with clocks[c]:
                    out = fast[c](image)
                diff[c] = max(diff[c], float((out - ref).abs().max()))
                masks[c].append(logits_to_mask(out))
    if scoring_n != args.threads:  # the inference form at the scoring thread count, on the same batches
        best = min(chunks, key=lambda c: clocks[c].cpu)
        more = Clock()
        torch.set_num_threads(scoring_n)
        with torch.no_grad(), more:
            flipped = [logits_to_mask(fast[best](b["image"])) for b in batches]
        torch.set_num_threads(args.threads)
    ref_mask = torch.cat(masks["ref"])
    rows.append((f"network: SegmenterNet, batches of {args.batch} (before)", clocks["ref"], None, ""))
    for c in chunks:
        flips = int((torch.cat(masks[c]) != ref_mask).sum())
        rows.append((f"network: inference form, {c} frames per call", None, clocks[c],
                     f"max |logit diff| {diff[c]:.1e}, {flips} of {ref_mask.numel():,} pixels flipped"))
    if scoring_n != args.threads:
        same = bool(torch.equal(torch.cat(flipped), torch.cat(masks[best])))
        rows.append((f"network: inference form, {best} per call, at {scoring_n} threads", None, more,
                     f"masks {'bit-identical to' if same else 'DIFFERENT from'} {args.threads} thread(s)"))

    target = torch.cat([b["mask"] for b in batches])
    families = labelled.families or []
    groups = [[k for k, f in enumerate(families) if f == fam] for fam in dict.fromkeys(families)]
    old, new = Clock(), Clock()
    with old:  # torchmetrics over the folder batch by batch, then over each family again (the path before)
        old_scores = []
        for idx in [list(range(len(target))), *groups]:
            iou, f1 = BinaryJaccardIndex(validate_args=False), BinaryF1Score(validate_args=False)
            for i in range(0, len(idx), args.batch):
                sel = idx[i : i + args.batch]
                p, t = ref_mask[sel].flatten(), target[sel].flatten().long()
                iou.update(p, t)
                f1.update(p, t)
            old_scores.append((float(iou.compute()), float(f1.compute())))
    with new:  # per-frame counts once, summed per family
        counts = torch.cat([confusion_counts(ref_mask[i : i + args.batch], target[i : i + args.batch])
                            for i in range(0, len(target), args.batch)])
        new_scores = [iou_f1(counts[idx]) for idx in [list(range(len(target))), *groups]]
    same = sum(a == b for a, b in zip(old_scores, new_scores, strict=True))
    rows.append((f"scores: folder + {len(groups)} families (torchmetrics / counts)", old, new,
                 f"{same} of {len(new_scores)} (IoU, F1) pairs bit-identical"))

    if args.repeats > 0:
        whole: dict[str, Clock] = {k: Clock() for k, t in trees.items() if t}
        with tempfile.TemporaryDirectory(prefix="segscore_") as tmp:
            for r in range(args.repeats):
                order = [k for k in ("before", "after") if trees[k]]
                for k in order if r % 2 == 0 else order[::-1]:
                    own = scoring_arg if k == "after" else None
                    c = child(trees[k], command(folder, ckpt, args.threads, Path(tmp) / f"{k}{r}", own))
                    whole[k].wall += c.wall / args.repeats
                    whole[k].cpu += c.cpu / args.repeats
            note = ""
            if trees["before"]:
                note = metric_diff(Path(tmp) / "before0" / "metrics.json", Path(tmp) / "after0" / "metrics.json")
        rows.append((f"whole command (mean of {args.repeats})", whole.get("before"), whole["after"], note))

    table = Table(title=f"Scoring {folder} at {args.threads} thread(s) (after: scoring at {scoring}); "
                        f"load average {load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end")
    for col in ("stage", "before: wall s", "before: CPU s", "after: wall s", "after: CPU s", "CPU before / after",
                "check"):
        table.add_column(col, justify="left" if col in ("stage", "check") else "right")
    ref_cpu = clocks["ref"].cpu
    for name, before, after, note in rows:
        ratio = ""
        if before is not None and after is not None and after.cpu > 0:
            ratio = f"{before.cpu / after.cpu:.2f}"
        elif before is None and name.startswith("network: inference") and after is not None:
            ratio = f"{ref_cpu / after.cpu:.2f}"
        table.add_row(name, *(f"{c.wall:.2f}" if c else "-" for c in (before,)),
                      f"{before.cpu:.2f}" if before else "-", f"{after.wall:.2f}" if after else "-",
                      f"{after.cpu:.2f}" if after else "-", ratio, note)
    Console(width=200).print(table)


if __name__ == "__main__":
    main()
