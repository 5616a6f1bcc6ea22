"""The ranges of the user-facing config values, each said once: in the table :data:`RULES`, keyed by the full
dotted key (``fnmatch`` patterns, ``*`` crossing dots), or, for a settings dataclass, on its fields
(:func:`setting`), where the dataclass itself and the config check (:mod:`selfmodel.config.values`) both read it.

Types come for free from the constructors' type hints (``config_values`` reads them for every ``_target_``
node, so a new option is type-checked without an entry here); this table adds what a type hint cannot say:
ranges, odd sizes, choices. A value that breaks a rule is refused with one line naming the full key, what is
allowed and what was given.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

Check = Callable[[object], bool]


@dataclass(frozen=True)
class Rule:
    """``ok(value)`` and the words that say what is allowed (``an integer >= 8``)."""

    allowed: str
    ok: Check


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def _nullable(rule: Rule, null: bool) -> Rule:
    if not null:
        return rule
    return Rule(rule.allowed + " or null", lambda v: v is None or rule.ok(v))


def Int(lo: int | None = None, hi: int | None = None, null: bool = False, odd: bool = False) -> Rule:  # noqa: N802
    """An integer in [lo, hi] (odd when ``odd``)."""
    words = "an odd integer" if odd else "an integer"
    if lo is not None and hi is not None:
        words += f" in [{lo}, {hi}]"
    elif lo is not None:
        words += f" >= {lo}"
    elif hi is not None:
        words += f" <= {hi}"
    rule = Rule(words, lambda v: _is_int(v) and (lo is None or v >= lo) and (hi is None or v <= hi)
                and (not odd or v % 2 == 1))
    return _nullable(rule, null)


def Num(lo: float | None = None, hi: float | None = None, null: bool = False,  # noqa: N802
        lo_open: bool = False, hi_open: bool = False) -> Rule:
    """A finite number in [lo, hi] (open ends where asked)."""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    if lo is not None and hi is not None:
        words = f"in {left}{lo}, {hi}{right}"
    elif lo is not None:
        words = f"a number {'>' if lo_open else '>='} {lo}"
    elif hi is not None:
        words = f"a number {'<' if hi_open else '<='} {hi}"
    else:
        words = "a finite number"

    def ok(v: object) -> bool:
        if not _is_num(v):
            return False
        x = float(v)
        return ((lo is None or (x > lo if lo_open else x >= lo))
                and (hi is None or (x < hi if hi_open else x <= hi)))

    return _nullable(Rule(words, ok), null)


def Bool(null: bool = False) -> Rule:  # noqa: N802
    return _nullable(Rule("true or false", lambda v: isinstance(v, bool)), null)


def Choice(*values: object, null: bool = False) -> Rule:  # noqa: N802
    return _nullable(Rule("one of " + ", ".join(str(v) for v in values), lambda v: v in values), null)


def Text(null: bool = False) -> Rule:  # noqa: N802
    return _nullable(Rule("a string", lambda v: isinstance(v, str)), null)


def _max_time(v: object) -> bool:
    if v is None or isinstance(v, dict):
        return True
    if not isinstance(v, str):
        return False
    parts = v.split(":")
    return len(parts) == 4 and all(p.isdigit() for p in parts)


def setting(default: Any, rule: Rule) -> Any:
    """A dataclass field with its default and its :class:`Rule` (read by :func:`check_settings` and the config
    check).

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Grid:
        ...     resolution: int = setting(32, Int(2))
        ...     def __post_init__(self):
        ...         check_settings(self, "model.grid")
        >>> Grid(1)
        Traceback (most recent call last):
        ...
        ValueError: model.grid.resolution must be an integer >= 2, got 1
    """
    return field(default=default, metadata={"rule": rule})


def field_rule(cls: type, name: str) -> Rule | None:
    """The :class:`Rule` of the dataclass field ``name`` of ``cls`` (None: none, or no such field)."""
    return next((f.metadata.get("rule") for f in fields(cls) if f.name == name), None)


def check_settings(obj: Any, key: str) -> None:
    """Every field of the dataclass instance ``obj`` that has a rule obeys it; else one ValueError naming
    ``key.<field>``, what is allowed and what was given."""
    for f in fields(obj):
        rule = f.metadata.get("rule")
        value = getattr(obj, f.name)
        if rule is not None and not rule.ok(value):
            raise ValueError(f"{key}.{f.name} must be {rule.allowed}, got {value!r}")


POSITIVE = Num(0, lo_open=True)
FRACTION = Num(0, 1)

#: full dotted key (fnmatch pattern) -> rule. The first matching pattern decides.
RULES: dict[str, Rule] = {
    # top level
    "seed": Int(0, 2**32 - 1),
    "num_threads": Int(1, null=True),
    "ckpt_path": Text(null=True),
    "ckpt_on_damaged": Bool(),
    "optimized_metric": Text(null=True),
    # data
    "data.resolution": Int(8),
    "data.n_train": Int(1),
    "data.n_val": Int(1),
    "data.n_test": Int(1),
    "data.batch_size": Int(1),
    "data.eval_batch_size": Int(1),
    "data.num_workers": Int(0),
    "data.val_subset": Int(1, null=True),
    "data.motion_cue": Bool(),
    "data.progress": Bool(),
    "data.fresh_each_epoch": Bool(),
    "data.variant": Choice("intact", "short_link", "bent_link", "no_end_effector"),
    "data.mask_threshold": FRACTION,
    "data.workspace_radius": Num(0, lo_open=True, null=True),
    "data.angle_units": Choice("degrees", "radians"),
    # trainer
    "trainer.max_steps": Rule("an integer >= 1, or -1 (no step limit)", lambda v: _is_int(v) and (v >= 1 or v == -1)),
    "trainer.max_epochs": Rule("an integer >= 1, or -1 (no epoch limit)",
                               lambda v: v is None or (_is_int(v) and (v >= 1 or v == -1))),
    "trainer.max_time": Rule('null or "DD:HH:MM:SS"', _max_time),
    "trainer.val_check_interval": Rule("an integer >= 1 (steps) or a fraction in (0, 1], or null",
                                       lambda v: v is None or (_is_int(v) and v >= 1)
                                       or (_is_num(v) and 0 < float(v) <= 1)),
    "trainer.log_every_n_steps": Int(1),
    "trainer.num_sanity_val_steps": Int(-1),
    "trainer.gradient_clip_val": Num(0, null=True),
    "trainer.enable_progress_bar": Bool(),
    "trainer.enable_model_summary": Bool(),
    "trainer.deterministic": Rule("true, false or warn", lambda v: v in (True, False, "warn")),
    "trainer.accelerator": Choice("cpu", "gpu", "cuda", "mps", "tpu", "auto"),
    "logger.*.offline": Rule("true, false or auto (offline unless a wandb key is configured)",
                             lambda v: v in (True, False, "auto")),
    # the self-model and the segmenter (model.module)
    "model.module.lr": POSITIVE,
    "model.module.lr_final": POSITIVE,
    "model.module.decay_steps": Int(1, null=True),
    "model.module.warmup_steps": Int(0),
    "model.module.warmup_crop": Num(0, 1, lo_open=True),
    "model.module.rays_per_image": Int(1),
    "model.module.focus_fraction": FRACTION,
    "model.module.focus_dilation": Int(0),
    "model.module.focus_region": Choice("mask", "edge"),
    "model.module.collapse_patience": Int(1),
    "model.module.render_chunk_points": Int(1),
    "model.module.coarse_threshold": FRACTION,
    "model.module.coarse_dilation": Int(0),
    "model.module.seed": Int(0, 2**32 - 1),
    "model.module.field.width": Int(1),
    "model.module.field.num_frequencies": Int(0),
    "model.module.field.joint_frequencies": Int(0, null=True),
    "model.module.field.kinematic_injection": Choice("trunk", "every_layer", "gated"),
    "model.module.field.density_bias": Num(),
    "model.module.field.n_joints": Int(1, 7, null=True),
    "model.module.field.virtual_frame_prior": Rule("true, false or auto",
                                                   lambda v: isinstance(v, bool) or v == "auto"),
    "model.module.static_threshold": Num(0, 1, null=True),
    "model.module.prepare_frames": Int(1),
    "model.module.convention_frames": Int(1),
    "model.module.renderer.num_samples": Int(2),
    "model.module.renderer.workspace_radius": Num(0, lo_open=True, null=True),
    "model.module.renderer.mode": Choice("ffksm", "max", "nerf"),
    "model.module.renderer.activation": Choice("softplus", "relu"),
    "model.module.renderer.train_clamp": Choice("none", "straight_through"),
    "model.module.renderer.clamp": Bool(),
    "model.module.renderer.sampling": Choice("uniform", "occupied"),
    "model.module.renderer.march_steps": Int(2),
    "model.module.pe_bands": Int(0),
    "model.module.width": Int(1),
    "model.module.depth": Int(1, 4),
    "model.module.motion_input": Choice("diff", "both"),
    "model.module.robot_weight": POSITIVE,
    "model.module.dice_weight": Num(0),
    "model.module.weight_decay": Num(0),
    "model.train_denoise": Rule("true, false or a fraction in [0, 1]",
                                lambda v: isinstance(v, bool) or (_is_num(v) and 0 <= float(v) <= 1)),
    "model.motion_cue": Bool(),
    "model.scene_camera": Choice("per_frame", "fixed", "none"),
    "model.evaluation.n_3d_poses": Int(0),
    "model.evaluation.voxel_resolution": Int(2),
    "model.evaluation.density_threshold": FRACTION,
    "model.evaluation.n_surface_points": Int(1),
    "model.evaluation.n_picture_poses": Int(0),
    "model.evaluation.n_poses": Int(1),
    "model.evaluation.max_batches": Int(1, null=True),
    "model.evaluation.heldout_grid": Bool(),
    "model.evaluation.fold_batchnorm": Bool(),
    "model.evaluation.net_batch": Int(1, null=True),
    "model.evaluation.num_threads": Rule("an integer >= 1, all or null",
                                         lambda v: v is None or v == "all" or (_is_int(v) and v >= 1)),
    # corruptions (noise=, and the segmenter's grid)
    "noise.p": FRACTION,
    "noise.sigma": Num(0),
    "noise.kernel_size": Int(1, odd=True, null=True),
    "*corruptions.*.p": FRACTION,
    "*corruptions.*.sigma": Num(0),
    # denoisers (denoise=, auto's nested filters, the segmenter's grid denoiser)
    "*denoise*.search_size": Int(1, odd=True),
    "*denoise*.patch_size": Int(1, odd=True),
    "*denoise*.kernel_size": Int(1, odd=True, null=True),
    "*denoise*.median_size": Int(1, odd=True),
    "*denoise*.sigma": Num(0, null=True),
    "*denoise*.h_factor": POSITIVE,
    "*denoise*.h_power": Num(),
    "*denoise*.min_sigma": Num(0),
    "*denoise*.k": POSITIVE,
    "*denoise*.sigma_scale": POSITIVE,
    "*denoise*.blend": FRACTION,
    "*denoise*.threshold": FRACTION,
    "*denoise*.candidate": FRACTION,
    # segment=
    "segment.threshold": FRACTION,
    "segment.temperature": Num(0),
    # backgrounds
    "*background*.min_crop": Num(0, 1, lo_open=True),
    "*background*.blur_prob": FRACTION,
    "*background*.value": FRACTION,
    "*background*.seed_offset": Int(0),
}
