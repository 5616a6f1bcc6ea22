"""The real arm: Dynamixel XL330 servo bus, cameras, crash-safe recordings (see docs/real_arm.md).

- ``hardware.bus``: :class:`ServoBus` and :class:`DynamixelBus` (imports ``dynamixel_sdk`` only when opened).
- ``hardware.fake_bus``: Protocol 2.0 servos on a pseudo-terminal, for tests with the unmodified SDK.
- ``hardware.sim_arm``: a MuJoCo arm behind the same interface; ``hardware.camera``: OpenCV and sim cameras.
- ``hardware.recording``: the on-disk format; ``hardware.record`` and ``hardware.calibrate``: the commands.
"""
