"""Write a scene test set as a labelled folder: ``python -m selfmodel.data.export_labelled --out DIR``.

    python -m selfmodel.data.export_labelled --out DIR                       # the 8 hard families x 50 frames
    python -m selfmodel.data.export_labelled --out DIR --families dark motion --per-family 20 --textures photos

Every family gets its own poses (valid poses of the simulated arm, drawn from ``--seed`` and the family) and
its own scenes (the ``test`` split's seeds with ``--seed-offset``, by default far from training's 0, so the
scenes are ones training never drew); ``--textures photos`` puts scikit-image's photographs on the walls
instead of the procedural textures training uses. The folder holds ``frames/``, ``masks/`` (the visible arm),
``joints.csv`` and ``families.csv`` (see :mod:`selfmodel.data.labelled`), written atomically.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from selfmodel.data.labelled import write_labelled
from selfmodel.data.scene_families import HARD_FAMILIES, SCENE_FAMILIES
from selfmodel.data.scenes import SceneBackground
from selfmodel.data.seeding import sample_seed
from sim.arm import ArmSimulator


def export(
    out: str, families: list[str], per_family: int, seed: int = 0, resolution: int = 100, textures: str = "photos",
    texture_dir: str | None = None, seed_offset: int = 1000, width: int = 640, height: int = 480, workers: int = 2,
    texture_size: int = 256, textures_per_family: int = 8, progress: bool = True,
) -> None:
    """Render ``per_family`` frames of each family and write them as a labelled folder at ``out``."""
    if per_family < 1:
        raise ValueError(f"--per-family must be >= 1, got {per_family}")
    sim = ArmSimulator(resolution=resolution)
    frames, masks, qs, names = [], [], [], []
    for k, fam in enumerate(families):
        bg = SceneBackground(families=[fam], textures=textures, dir=texture_dir, seed_offset=seed_offset + k,
                             texture_seed=1 + seed_offset, width=width, height=height, workers=workers,
                             texture_size=texture_size, textures_per_family=textures_per_family)
        q = sim.sample_valid_poses(per_family, rng=sample_seed(seed, "test", k, stream=98))
        r = bg.render_split(sim, q, "test", seed, progress=progress)
        frames.append(r.rgb)
        masks.append(r.robot_mask)
        qs.append(r.q)
        names += [fam] * len(q)
    write_labelled(out, np.concatenate(frames), np.concatenate(masks), np.concatenate(qs), names)
    sim.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the folder to write (must not exist or be empty)")
    parser.add_argument("--families", nargs="+", default=list(HARD_FAMILIES), help="scene families")
    parser.add_argument("--per-family", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seed-offset", type=int, default=1000, help="scene stream (training uses 0)")
    parser.add_argument("--resolution", type=int, default=100)
    parser.add_argument("--textures", default="photos", choices=["procedural", "photos", "dir"])
    parser.add_argument("--texture-dir", default=None, help="photo folder for --textures dir")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--texture-size", type=int, default=256)
    parser.add_argument("--textures-per-family", type=int, default=8)
    args = parser.parse_args(argv)
    unknown = [f for f in args.families if f not in SCENE_FAMILIES]
    if unknown:
        print(f"error: --families: unknown family {unknown[0]!r}; allowed: {', '.join(SCENE_FAMILIES)}",
              file=sys.stderr)
        return 2
    try:
        export(args.out, args.families, args.per_family, seed=args.seed, resolution=args.resolution,
               textures=args.textures, texture_dir=args.texture_dir, seed_offset=args.seed_offset,
               width=args.width, height=args.height, workers=args.workers, texture_size=args.texture_size,
               textures_per_family=args.textures_per_family)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {len(args.families) * args.per_family} frames of {', '.join(args.families)} to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
