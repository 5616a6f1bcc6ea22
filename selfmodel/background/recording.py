"""Scene recordings: one room held for a run of frames while the arm moves, as a real robot records itself.

A real robot never sees a fresh room in every frame: it records many frames in one place, from one camera,
knowing its joint angles. With ``background.recording_frames = N`` the frames of a split come in recordings of
``N`` consecutive frames (the last one may be shorter). Within a recording the scene (walls, table, clutter,
lights, the arm's look), the camera and the camera's settings are drawn once; what changes from frame to frame
is the arm's pose and what a real camera adds over time:

- the sensor noise and compression of every frame (drawn per frame, as always);
- a slow drift of the exposure (:attr:`RecordingDrift.exposure_ev`, peak to peak, in stops) and of the
  white balance (:attr:`RecordingDrift.white_balance`, relative gains): auto-exposure and auto white balance
  following the moving arm;
- in family ``distractor``, a large object that moves through the room along a straight line over the
  recording (behind or in front of the arm);
- in family ``light_change``, the lights switched to another intensity at one frame of the recording.

:class:`RecordingPlan` holds what a recording draws once; :meth:`RecordingPlan.spec_at` and
:meth:`RecordingPlan.sensor_at` give frame ``k``'s scene and camera settings.

Example:
    >>> recording_index(130, 60), recording_ids(5, 2).tolist()
    ((2, 10), [0, 0, 1, 1, 2])
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import numpy as np

from selfmodel.corrupt.sensor import SensorParams
from sim.scene import SceneSpec

#: the size factor of the moving object of family ``distractor`` and the length of its path (m)
DISTRACTOR_SCALE = (1.8, 3.0)
DISTRACTOR_PATH_M = (0.25, 0.6)
#: the factor the lights of family ``light_change`` change by (dimmer or brighter), and where in the recording
LIGHT_CHANGE_FACTORS = ((0.35, 0.65), (1.5, 2.2))
LIGHT_CHANGE_AT = (0.3, 0.7)


def recording_index(i: int, frames: int) -> tuple[int, int]:
    """(recording, frame within it) of frame ``i`` of a split cut into recordings of ``frames`` frames."""
    if frames < 1:
        raise ValueError(f"background.recording_frames must be >= 1 here, got {frames}")
    return divmod(int(i), int(frames))


def recording_ids(n: int, frames: int) -> np.ndarray:
    """(n,) int32: the recording of every frame of a split of ``n`` frames (``frames`` per recording)."""
    return (np.arange(int(n)) // max(int(frames), 1)).astype(np.int32)


@dataclass(frozen=True)
class RecordingDrift:
    """How much a recording's camera settings drift over it (0: not at all).

    Attributes:
        exposure_ev: peak-to-peak exposure drift, in stops.
        white_balance: peak-to-peak drift of the red and blue gains, relative.
    """

    exposure_ev: float = 0.3
    white_balance: float = 0.06

    def __post_init__(self) -> None:
        for name, hi in (("exposure_ev", 4.0), ("white_balance", 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= hi:
                raise ValueError(f"background.recording_drift.{name} must be in [0, {hi}], got {value!r}")


@dataclass(frozen=True)
class RecordingPlan:
    """What one recording draws once: its scene and camera settings, their drift and its events."""

    spec: SceneSpec
    sensor: SensorParams
    length: int
    drift_phase: tuple[float, float, float]  # radians: exposure, red gain, blue gain
    drift_cycles: float  # slow cycles over the recording
    drift: RecordingDrift
    distractor: tuple[int, np.ndarray, np.ndarray] | None = None  # clutter index, start and end position
    light_change: tuple[int, float] | None = None  # first frame with the new lights, their factor

    def spec_at(self, k: int) -> SceneSpec:
        """Frame ``k``'s scene: the recording's, with its distractor moved and its lights changed."""
        if self.distractor is None and self.light_change is None:
            return self.spec
        spec = copy.deepcopy(self.spec)
        t = k / max(self.length - 1, 1)
        if self.distractor is not None:
            j, start, end = self.distractor
            spec.clutter[j].pos = (1.0 - t) * start + t * end
        if self.light_change is not None and k >= self.light_change[0]:
            factor = self.light_change[1]
            for light in spec.lights:
                light.rgb = np.clip(light.rgb * factor, 0.0, 3.0)
            if spec.ambient is not None:
                spec.ambient = float(min(spec.ambient * factor, 1.0))
        return spec

    def sensor_at(self, k: int, frame: SensorParams) -> SensorParams:
        """Frame ``k``'s camera settings: the recording's exposure, gamma, white balance, vignetting and focus,
        drifted; the motion blur, noise and compression of ``frame`` (that frame's own draw)."""
        t = 2 * math.pi * self.drift_cycles * k / max(self.length, 1)
        ev, red, blue = (math.sin(t + p) for p in self.drift_phase)
        gains = self.sensor.gains
        wb = 0.5 * self.drift.white_balance
        return replace(
            frame,
            exposure_ev=self.sensor.exposure_ev + 0.5 * self.drift.exposure_ev * ev,
            gamma=self.sensor.gamma,
            gains=(gains[0] * (1.0 + wb * red), gains[1], gains[2] * (1.0 + wb * blue)),
            vignetting=self.sensor.vignetting,
            defocus_px=self.sensor.defocus_px,
        )


def plan_recording(
    rng: np.random.Generator,
    spec: SceneSpec,
    sensor: SensorParams,
    length: int,
    drift: RecordingDrift,
    distractor: bool = False,
    light_change: bool = False,
) -> RecordingPlan:
    """The plan of one recording of ``length`` frames in scene ``spec`` with camera ``sensor`` (both drawn by
    the caller from the recording's generator ``rng``, which this advances)."""
    phase = tuple(float(v) for v in rng.uniform(0, 2 * math.pi, size=3))
    cycles = float(rng.uniform(0.5, 1.5))
    moving = None
    if distractor and spec.clutter:
        j = int(rng.integers(len(spec.clutter)))
        obj = spec.clutter[j]
        obj.size = obj.size * rng.uniform(*DISTRACTOR_SCALE)
        heading = rng.uniform(0, 2 * math.pi)
        step = rng.uniform(*DISTRACTOR_PATH_M) * np.array([0.0, math.cos(heading), 0.3 * math.sin(heading)])
        moving = (j, obj.pos - step / 2, obj.pos + step / 2)
    change = None
    if light_change:
        lo, hi = LIGHT_CHANGE_FACTORS[int(rng.integers(2))]
        at = int(round(rng.uniform(*LIGHT_CHANGE_AT) * max(length - 1, 1)))
        change = (at, float(rng.uniform(lo, hi)))
    return RecordingPlan(spec, sensor, int(length), phase, cycles, drift, moving, change)


__all__ = ["RecordingDrift", "RecordingPlan", "plan_recording", "recording_ids", "recording_index"]
