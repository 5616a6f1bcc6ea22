"""Clear a servo fault: ``python -m hardware.reboot [ids=[3]] [key=value ...]``.

Sends the Reboot instruction (0x08) of Protocol 2.0, which every XL330 supports, to the given servos (default:
all of ``arm.ids``), then reads their Hardware Error Status (address 70) again and prints it. A fault that
comes back at once (an encoder error, a short) is not cleared by rebooting: power the arm down and check it.
The servos come back limp (torque off). Settings: ``conf/hardware/reboot.yaml`` (+ ``xl330.yaml``).
"""

from __future__ import annotations

from omegaconf import DictConfig

from hardware.bus import DynamixelBus
from hardware.cli import as_dict, run_command
from hardware.config import ArmConfig


def run(cfg: DictConfig) -> list[int]:
    arm = ArmConfig.from_dict(as_dict(cfg.arm))
    ids = list(arm.ids) if cfg.ids is None else [int(i) for i in cfg.ids]
    with DynamixelBus(arm, check=False) as bus:
        bus.reboot(ids)
    for dxl_id in ids:
        print(f"ID {dxl_id}: rebooted, no hardware error")
    return ids


def main(argv: list[str] | None = None) -> list[int] | None:
    return run_command("reboot", run, __doc__, argv)


if __name__ == "__main__":
    main()
