"""Write a scene test set as a labelled folder: ``python -m selfmodel.data.export_labelled out=DIR``.

    python -m selfmodel.data.export_labelled out=DIR                        # the 8 hard families x 50 frames
    python -m selfmodel.data.export_labelled out=DIR families=[dark,motion] per_family=20 textures=photos
    python -m selfmodel.data.export_labelled out=DIR +sensor.enabled=[] +scene.clutter_front=[0,0]   # ablations
    python -m selfmodel.data.export_labelled out=DIR per_family=120 recording_frames=60 \
        '+scene.arm_colours=[black]'                                          # 2 one-scene recordings per family

The options are Hydra overrides of ``conf/export_labelled.yaml``, as for every command of the project. Every
family gets its own poses (valid poses of the simulated arm, drawn from ``seed`` and the family) and its own
scenes (the ``test`` split's seeds with ``seed_offset``, by default far from training's 0, so the scenes are ones
training never drew); ``textures=photos`` puts scikit-image's photographs on the walls instead of the procedural
textures training uses. ``+scene.KEY=VALUE`` and ``+sensor.KEY=VALUE`` set the settings of ``background.scene``
and ``background.sensor`` (conf/background/scene.yaml; unset keys keep their defaults), e.g. a set without the
camera model or without clutter, to measure what each part costs a segmenter; a family's own settings still win
over them, except parts switched off (a ``[0,0]`` count, ``arm_colours=[]``, ``sensor.enabled``). The folder
holds ``frames/``, ``masks/`` (the visible arm), ``joints.csv`` and ``families.csv`` (see
:mod:`selfmodel.data.labelled`), written atomically. With ``recording_frames=N`` each family's frames come as
recordings of N frames (one scene, camera and arm look each, the arm moving; ``background.recording_frames``),
listed in ``recordings.csv``.
"""

from __future__ import annotations

import numpy as np
from omegaconf import DictConfig, OmegaConf

from selfmodel.background.scene import TEXTURE_SOURCES, SceneBackground
from selfmodel.background.scene_families import HARD_FAMILIES, SCENE_FAMILIES
from selfmodel.base.commands import positive_option, run_command
from selfmodel.corrupt.sensor import SensorRanges
from selfmodel.data.labelled import write_labelled
from selfmodel.data.seeding import sample_seed
from sim.arm import ArmSimulator
from sim.scene import SceneRanges


def export(
    out: str, families: list[str], per_family: int, seed: int = 0, resolution: int = 100, textures: str = "photos",
    texture_dir: str | None = None, seed_offset: int = 1000, width: int = 640, height: int = 480, workers: int = 2,
    texture_size: int = 256, textures_per_family: int = 8, progress: bool = True, scene: dict | None = None,
    sensor: dict | None = None, recording_frames: int = 0,
) -> None:
    """Render ``per_family`` frames of each family and write them as a labelled folder at ``out``."""
    if per_family < 1:
        raise ValueError(f"per_family must be >= 1, got {per_family}")
    sim = ArmSimulator(resolution=resolution)
    frames, masks, qs, names, recordings = [], [], [], [], []
    for k, fam in enumerate(families):
        bg = SceneBackground(families=[fam], textures=textures, dir=texture_dir, seed_offset=seed_offset + k,
                             texture_seed=1 + seed_offset, width=width, height=height, workers=workers,
                             texture_size=texture_size, textures_per_family=textures_per_family,
                             scene=scene, sensor=sensor, recording_frames=recording_frames)
        q = sim.sample_valid_poses(per_family, rng=sample_seed(seed, "test", k, stream=98))
        r = bg.render_split(sim, q, "test", seed, progress=progress)
        frames.append(r.rgb)
        masks.append(r.robot_mask)
        qs.append(r.q)
        names += [fam] * len(q)
        if recording_frames:
            recordings += [f"{fam}_{int(rid)}" for rid in r.recording]
    write_labelled(out, np.concatenate(frames), np.concatenate(masks), np.concatenate(qs), names,
                   recordings if recording_frames else None)
    sim.close()


USAGE = ("usage: python -m selfmodel.data.export_labelled out=DIR [families=[dark,motion]] [per_family=N] [key=value] "
         "[+scene.KEY=VALUE] [+sensor.KEY=VALUE]")


def export_from_config(cfg: DictConfig, choices: dict) -> int:
    """Write the scene set ``cfg`` describes (conf/export_labelled.yaml) to ``cfg.out``."""
    if not cfg.get("out"):
        raise ValueError(f"out is required; {USAGE}")
    families = list(HARD_FAMILIES) if cfg.families is None else [str(f) for f in cfg.families]
    unknown = [f for f in families if f not in SCENE_FAMILIES]
    if unknown:
        raise ValueError(f"families: unknown family {unknown[0]!r}; allowed: {', '.join(SCENE_FAMILIES)}")
    if cfg.textures not in TEXTURE_SOURCES:
        raise ValueError(f"textures must be one of {', '.join(TEXTURE_SOURCES)}, got {cfg.textures!r}")
    counts = {key: positive_option(cfg, key, int) for key in ("per_family", "resolution", "width", "height",
                                                               "workers", "texture_size", "textures_per_family")}
    if cfg.get("recording_frames"):
        counts["recording_frames"] = positive_option(cfg, "recording_frames", int)
    parts = {}
    for key, ranges in (("scene", SceneRanges), ("sensor", SensorRanges)):
        node = cfg.get(key)
        if node is not None and not OmegaConf.is_dict(node):
            raise ValueError(f"{key} must be a mapping of background.{key} settings (+{key}.KEY=VALUE), got {node!r}")
        parts[key] = OmegaConf.to_container(node) if node is not None else {}
        ranges.from_config(parts[key], key=key)  # a bad setting fails naming the key the user typed
    export(str(cfg.out), families, seed=int(cfg.seed), textures=str(cfg.textures), texture_dir=cfg.texture_dir,
           seed_offset=int(cfg.seed_offset), **counts, **parts)
    print(f"wrote {len(families) * counts['per_family']} frames of {', '.join(families)} to {cfg.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_command("export_labelled", export_from_config, argv, usage=USAGE)


if __name__ == "__main__":
    raise SystemExit(main())
