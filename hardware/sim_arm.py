"""A simulated arm behind the :class:`~hardware.bus.ServoBus` interface, rendered with MuJoCo.

:class:`SimArmBus` behaves like the real arm as far as the recorder can tell: goals outside the limits are
refused, torque goes on holding the measured pose, joints move towards their goals at a finite speed only while
torque is on, and measured positions are quantised to the servos' 4096 ticks per revolution through the same
calibration as the real bus. Time is virtual (each poll advances it by ``config.poll_interval``), so a
simulated recording runs as fast as MuJoCo renders. :meth:`SimArmBus.render` draws the measured pose with
``sim.arm.ArmSimulator``.
"""

from __future__ import annotations

import numpy as np

from hardware.config import ArmConfig
from hardware.servo import ServoBus
from sim.arm import ArmSimulator
from sim.robot import RobotOptions


class SimArmBus(ServoBus):
    """Simulated servos.

    Args:
        config: arm configuration (limits, calibration, settle tolerance); the port is unused.
        resolution: square side of rendered frames, pixels.
        speed: joint speed while moving, rad/s (XL330-M288 unloaded: about 10 rad/s).
        variant: ``sim.arm`` robot variant.
        robot: which robot the simulator builds (``sim.robot.RobotOptions``; its variant is ``variant``);
            None: the project's 4-DOF arm. Its moving joints are the servos of ``config``, in order.
        simulator: that robot's simulator if the caller built it already (else built on first use).
    """

    def __init__(
        self, config: ArmConfig, resolution: int = 100, speed: float = 6.0, variant: str = "intact",
        robot: RobotOptions | None = None, simulator: ArmSimulator | None = None,
    ) -> None:
        super().__init__(config)
        if speed <= 0:
            raise ValueError(f"sim arm speed must be > 0 rad/s, got {speed}")
        if resolution < 8:
            raise ValueError(f"sim arm resolution must be >= 8 px, got {resolution}")
        self.speed, self.resolution, self.variant = speed, resolution, variant
        self.robot = robot
        self._q = np.asarray(config.rest, dtype=np.float64).copy()
        self._target = self._q.copy()
        self._time = 0.0
        self._last = 0.0
        self.torque_on = False
        self._simulator = simulator

    @property
    def simulator(self):
        if self._simulator is None:
            self._simulator = ArmSimulator(variant=self.variant, resolution=self.resolution, robot=self.robot)
        return self._simulator

    def _now(self) -> float:
        return self._time

    def _sleep(self, seconds: float) -> None:
        self._time += seconds

    def _advance(self) -> None:
        dt, self._last = self._time - self._last, self._time
        if self.torque_on and dt > 0:
            delta = self._target - self._q
            step = self.speed * dt
            self._q = np.where(np.abs(delta) <= step, self._target, self._q + step * np.sign(delta))

    def _torque_on(self) -> None:
        self._advance()
        self.torque_on = True

    def _torque_off(self) -> None:
        self._advance()
        self.torque_on = False

    def read_positions(self) -> np.ndarray:
        self._advance()
        return self.config.to_radians(self.config.to_ticks(self._q))

    def _send_goals(self, q: np.ndarray) -> None:
        self._advance()
        self._target = q.copy()

    def is_valid(self, q: np.ndarray) -> bool:
        """False when the pose self-collides or touches the ground (``ArmSimulator.is_valid``)."""
        return bool(self.simulator.is_valid(np.asarray(q, dtype=np.float64)))

    def render(self) -> np.ndarray:
        """The camera's view of the current (true, unquantised) pose: (H, W, 3) uint8 RGB."""
        self._advance()
        return np.asarray(self.simulator.render(self._q).rgb)
