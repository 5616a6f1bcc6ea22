"""Measure calibration offsets: ``python -m hardware.calibrate [--config YAML] [key=value ...]``.

Torque stays off. Hold the arm in its zero pose (every joint at q = 0, as in the simulator: see
docs/real_arm.md) and the command prints each servo's raw position and the ``arm.offsets`` that make that pose
read as zero. Directions are not measured: check them by moving one joint by hand and watching the sign.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from hardware.config import TICKS_PER_REV, ArmConfig


def measure_offsets(config: ArmConfig, samples: int = 5) -> list[int]:
    """Offsets (ticks) that make the arm's current pose read as q = 0, averaged over ``samples`` reads."""
    from hardware.bus import DynamixelBus

    raw = dataclasses.replace(config, offsets=(0,) * config.n_joints, directions=(1,) * config.n_joints)
    with DynamixelBus(raw) as bus:
        bus.disable_torque()
        q = np.mean([bus.read_positions() for _ in range(samples)], axis=0)
    return [int(round(v * TICKS_PER_REV / (2 * math.pi))) for v in q]


def main(argv: list[str] | None = None) -> list[int]:
    from hardware.record import DEFAULT_CONFIG, load_config

    parser = argparse.ArgumentParser(prog="python -m hardware.calibrate", description=__doc__.split("\n")[0])
    parser.add_argument("--config", default=str(DEFAULT_CONFIG))
    parser.add_argument("overrides", nargs="*", help="config overrides key=value, e.g. arm.port=/dev/ttyUSB1")
    args = parser.parse_args(argv)
    cfg = ArmConfig.from_dict(load_config(args.config, args.overrides)["arm"])
    offsets = measure_offsets(cfg)
    for name, dxl_id, off in zip(cfg.joint_names, cfg.ids, offsets, strict=True):
        print(f"{name:>10} (ID {dxl_id}): raw {2048 + off:5d} ticks -> offset {off:+d}")
    print(f"arm.offsets: {offsets}")
    return offsets


if __name__ == "__main__":
    main()
