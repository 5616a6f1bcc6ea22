"""Measure calibration offsets: ``python -m hardware.calibrate [key=value ...]``.

Torque stays off. Hold the arm in its zero pose (every joint at q = 0, as in the simulator: see
docs/real_arm.md) and the command prints each servo's raw position and the ``arm.offsets`` that make that pose
read as zero. Directions are not measured: check them by moving one joint by hand and watching the sign.
Settings: ``conf/hardware/calibrate.yaml`` (+ ``xl330.yaml``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from omegaconf import DictConfig

from hardware.bus import DynamixelBus
from hardware.cli import as_dict, run_command
from hardware.config import DEFAULT_LIMITS, TICKS_PER_REV, ArmConfig


def measure_offsets(config: ArmConfig, samples: int = 5) -> list[int]:
    """Offsets (ticks) that make the arm's current pose read as q = 0, averaged over ``samples`` measurements
    (each of two agreeing reads: a glitch is read again, never averaged in)."""
    if samples < 1:
        raise ValueError(f"samples = {samples}; must be >= 1")
    n = config.n_joints
    # raw ticks: no calibration, and limits that fit any servo's EEPROM range (nothing moves: torque is off)
    raw = dataclasses.replace(config, offsets=(0,) * n, directions=(1,) * n, limits=DEFAULT_LIMITS[:1] * n,
                              rest=(0.0,) * n)
    with DynamixelBus(raw, check=False) as bus:
        bus.disable_torque()
        q = np.mean([bus.measure(None) for _ in range(samples)], axis=0)
    return [int(round(v * TICKS_PER_REV / (2 * math.pi))) for v in q]


def run(cfg: DictConfig) -> list[int]:
    arm = ArmConfig.from_dict(as_dict(cfg.arm))
    offsets = measure_offsets(arm, int(cfg.samples))
    for name, dxl_id, off in zip(arm.joint_names, arm.ids, offsets, strict=True):
        print(f"{name:>10} (ID {dxl_id}): raw {2048 + off:5d} ticks -> offset {off:+d}")
    print(f"arm.offsets: {offsets}")
    return offsets


def main(argv: list[str] | None = None) -> list[int] | None:
    return run_command("calibrate", run, __doc__, argv)


if __name__ == "__main__":
    main()
