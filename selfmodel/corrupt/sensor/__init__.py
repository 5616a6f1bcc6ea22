"""A real camera's optics and sensor, applied to rendered frames.

- :mod:`selfmodel.corrupt.sensor.effects`: each effect as a pure function on (B, C, H, W) images plus an ``nn.Module``
  (exposure, white balance, vignetting, defocus, motion blur, Poisson–Gaussian noise, tone curve, JPEG, crop,
  area downsampling);
- :mod:`selfmodel.corrupt.sensor.camera`: one frame's parameters, their documented ranges, the seeded draw and the
  pipeline in a camera's order.
"""

from selfmodel.corrupt.sensor.camera import SensorParams, SensorRanges, apply_sensor, sample_sensor
from selfmodel.corrupt.sensor.effects import (
    Defocus,
    Exposure,
    Jpeg,
    MotionBlur,
    PoissonGaussianNoise,
    ToneCurve,
    Vignetting,
    WhiteBalance,
    area_downsample,
    center_crop_square,
    defocus,
    disc_kernel,
    exposure,
    from_uint8,
    jpeg,
    motion_blur,
    poisson_gaussian_noise,
    to_uint8,
    tone_curve,
    vignetting,
    vignetting_field,
    white_balance,
)

__all__ = [
    "Defocus", "Exposure", "Jpeg", "MotionBlur", "PoissonGaussianNoise", "SensorParams", "SensorRanges",
    "ToneCurve", "Vignetting", "WhiteBalance", "apply_sensor", "area_downsample", "center_crop_square", "defocus",
    "disc_kernel", "exposure", "from_uint8", "jpeg", "motion_blur", "poisson_gaussian_noise", "sample_sensor",
    "to_uint8", "tone_curve", "vignetting", "vignetting_field", "white_balance",
]
