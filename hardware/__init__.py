"""The real arm: Dynamixel XL330 servo bus, cameras, crash-safe recordings (see docs/real_arm.md).

- ``hardware.servo``: the :class:`ServoBus` interface, limited and fault-checked motion, checked reads;
  ``hardware.motion``: interpolated, collision-checked paths within the speed limits; ``hardware.readings``:
  when a position read is plausible; ``hardware.faults``: every failure as one line (servo, joint, remedy).
- ``hardware.bus``: :class:`DynamixelBus` (imports ``dynamixel_sdk`` only when opened); ``hardware.protocol``:
  Protocol 2.0 framing and the Hardware Error Status bits; ``hardware.fake_bus``: Protocol 2.0 servos on a
  pseudo-terminal, with fault injection, for tests with the unmodified SDK.
- ``hardware.sim_arm``: a MuJoCo arm behind the same interface; ``hardware.camera``: OpenCV and sim cameras.
- ``hardware.charuco``: ChArUco calibration (the camera file itself is ``sim.camera_file``'s).
- ``hardware.recording``: the on-disk format and its checks.
- Commands (Hydra, ``conf/hardware/``; ``hardware.cli``): ``hardware.record``, ``hardware.calibrate``,
  ``hardware.reboot``, ``hardware.calibrate_camera``, ``hardware.preview``.
"""
