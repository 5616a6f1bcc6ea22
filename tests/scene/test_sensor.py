"""Each camera-model effect does what it says on a known image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from selfmodel.corrupt.sensor import (
    SensorParams,
    SensorRanges,
    apply_sensor,
    area_downsample,
    center_crop_square,
    defocus,
    exposure,
    jpeg,
    motion_blur,
    poisson_gaussian_noise,
    sample_sensor,
    tone_curve,
    vignetting,
    white_balance,
)
from selfmodel.corrupt.sensor.buffer import motion_blur_hwc, vignetting_gain_hwc
from selfmodel.corrupt.sensor.camera import _BLACK, _DECODE_LUT
from selfmodel.corrupt.sensor.effects import disc_kernel, vignetting_field


def _photo(seed: int = 0, size: int = 64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(1, 3, 8, 8, generator=g)
    return torch.nn.functional.interpolate(low, size=(size, size), mode="bilinear", align_corners=False)


def test_jpeg_quality_100_is_near_lossless_and_10_is_not():
    x = _photo()
    psnr = lambda y: (10 * torch.log10(1 / ((y - x) ** 2).mean())).item()  # noqa: E731
    assert psnr(jpeg(x, 100)) > 37.0  # 8-bit rounding and 4:2:0 chroma subsampling only
    assert (jpeg(x, 100) - x).abs().mean() < 2 / 255
    assert psnr(jpeg(x, 10)) < psnr(jpeg(x, 100)) - 8.0


def test_vignetting_darkens_the_corners_by_the_set_factor():
    out = vignetting(torch.ones(1, 3, 60, 80), 0.3)
    corner = out[0, 0, 0, 0].item()
    assert corner == pytest.approx(0.7, abs=0.02)
    assert out[0, 0, 30, 40].item() == pytest.approx(1.0, abs=1e-3)
    # On the centred crop of a wider sensor the crop's corner is darkened less, by the sensor's geometry.
    crop = vignetting(torch.ones(1, 3, 60, 60), 0.3, sensor=(80, 60))
    assert 0.7 < crop[0, 0, 0, 0].item() < 0.9


def test_exposure_white_balance_and_tone_curve():
    x = torch.full((1, 3, 2, 2), 0.2)
    assert exposure(x, 1.0)[0, 0, 0, 0].item() == pytest.approx(0.4)
    assert exposure(x, 4.0).max().item() == 1.0  # clipped: overexposed
    wb = white_balance(x, torch.tensor([1.5, 1.0, 0.5]))[0, :, 0, 0]
    assert wb.tolist() == pytest.approx([0.3, 0.2, 0.1])
    assert tone_curve(torch.full((1, 1, 1, 1), 0.25), 2.0).item() == pytest.approx(0.5)


def test_defocus_keeps_energy_and_spreads_a_point_over_its_disc():
    x = torch.zeros(1, 1, 21, 21)
    x[0, 0, 10, 10] = 1.0
    y = defocus(x, 3.0)
    assert y.sum().item() == pytest.approx(1.0, abs=1e-5)
    assert y[0, 0, 10, 13].item() > 0 and y[0, 0, 10, 15].item() == 0  # inside the radius, not beyond
    assert torch.equal(defocus(x, 0.0), x)


def test_motion_blur_smears_along_the_flow_only():
    x = torch.zeros(1, 1, 9, 21)
    x[0, 0, 4, 10] = 1.0
    flow = torch.zeros(1, 2, 9, 21)
    flow[:, 0, 4, 4:17] = 8.0  # horizontal motion of 8 px over the exposure along row 4
    y = motion_blur(x, flow, samples=9)
    assert y[0, 0, 4, 6:15].gt(0).sum() >= 7  # smeared left and right of the point along x
    assert y[0, 0, 3].abs().sum() == 0 and y[0, 0, 5].abs().sum() == 0  # not across
    assert y[0, 0, 4, 0] == 0
    assert torch.equal(motion_blur(x, torch.zeros_like(flow)), x)


def test_poisson_gaussian_noise_variance_grows_with_intensity():
    g = torch.Generator().manual_seed(0)
    shot, read = 0.01, 0.0004
    for level in (0.1, 0.5):
        y = poisson_gaussian_noise(torch.full((1, 1, 300, 300), level), shot, read, g)
        assert y.var().item() == pytest.approx(shot * level + read, rel=0.05)
        assert y.mean().item() == pytest.approx(level, abs=0.005)


def test_neutral_camera_returns_the_image_bit_exact_and_each_effect_changes_it():
    rgb = (np.random.default_rng(0).random((32, 32, 3)) * 255).astype(np.uint8)
    assert apply_sensor(rgb, SensorParams()) is rgb
    # Round trip through linear light with the display gamma, no effect: the same bytes.
    assert np.array_equal(apply_sensor(rgb, SensorParams(jpeg_quality=0, exposure_ev=1e-12)), rgb)
    for change in ({"exposure_ev": 1.0}, {"gamma": 1.5}, {"gains": (1.2, 1.0, 0.8)}, {"vignetting": 0.5},
                   {"defocus_px": 2.0}, {"shot_noise": 0.01}, {"jpeg_quality": 30}):
        out = apply_sensor(rgb, SensorParams(**change), generator=torch.Generator().manual_seed(0))
        assert not np.array_equal(out, rgb), change


def test_sampling_respects_ranges_and_switches():
    rng = np.random.default_rng(0)
    off = sample_sensor(rng, SensorRanges.off())
    assert off.is_neutral()
    r = SensorRanges.from_config(
        {"jpeg_quality": [50, 60], "vignetting": [0.2, 0.2], "enabled": ["jpeg", "vignetting"]}
    )
    for _ in range(20):
        p = sample_sensor(rng, r)
        assert 50 <= p.jpeg_quality <= 60 and p.vignetting == 0.2 and p.exposure_ev == 0.0
    with pytest.raises(ValueError, match="background.sensor.enabled"):
        SensorRanges.from_config({"enabled": ["bloom"]})
    with pytest.raises(ValueError, match="background.sensor.gamma"):
        SensorRanges.from_config({"gamma": [3.0, 2.0]})


def test_crop_and_area_downsample():
    x = torch.arange(2 * 3 * 4 * 6, dtype=torch.float32).reshape(2, 3, 4, 6)
    c = center_crop_square(x)
    assert c.shape == (2, 3, 4, 4) and torch.equal(c, x[..., 1:5])
    frames = np.zeros((1, 480, 480, 3), np.uint8)
    frames[0, :, :240] = 200
    small = area_downsample(frames, 100)
    assert small.shape == (1, 100, 100, 3)
    assert small[0, 0, :50].min() == 200 and small[0, 0, 50:].max() == 0


def _composed(rgb: np.ndarray, p: SensorParams, sensor=None) -> np.ndarray:
    """The camera chain written with the tensor functions, one after the other (the reference)."""
    x = (torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0) ** 2.2
    x = defocus(x, p.defocus_px)
    x = exposure(x, p.exposure_ev)
    x = white_balance(x, torch.tensor(p.gains))
    x = vignetting(x, p.vignetting, sensor)
    x = tone_curve(x, p.gamma)
    if p.jpeg_quality:
        x = jpeg(x, p.jpeg_quality)
    return (x.clamp(0, 1) * 255).round().to(torch.uint8)[0].permute(1, 2, 0).numpy()


def test_the_fast_camera_chain_equals_the_composed_tensor_functions():
    rgb = (_photo(3, 96)[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    # Every value round-trips through linear light exactly.
    ramp = np.repeat(np.arange(256, dtype=np.uint8)[None, :, None], 3, axis=2)
    assert np.array_equal(apply_sensor(ramp, SensorParams(exposure_ev=1e-12)), ramp)
    for p in (SensorParams(exposure_ev=0.6, gains=(1.2, 1.0, 0.85), vignetting=0.4, defocus_px=1.7, gamma=2.5),
              SensorParams(exposure_ev=-0.8, gains=(0.9, 1.0, 1.2), gamma=1.9),
              SensorParams(defocus_px=2.5, vignetting=0.2, jpeg_quality=70)):
        fast = apply_sensor(rgb, p, sensor=(128, 96)).astype(int)
        ref = _composed(rgb, p, sensor=(128, 96)).astype(int)
        assert np.abs(fast - ref).max() <= 1 if not p.jpeg_quality else np.abs(fast - ref).mean() < 0.05, p
    # Motion blur and noise: the same along the flow, and the noise has the stated variance.
    flow = np.zeros((96, 96, 2), np.float32)
    flow[40:60, 30:70, 0] = 6.0
    p = SensorParams(motion=0.2)
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255.0
    ref = tone_curve(motion_blur(x ** 2.2, torch.from_numpy(flow).permute(2, 0, 1)[None], 9), 2.2)
    ref = (ref * 255).round()[0].permute(1, 2, 0).numpy().astype(int)
    assert np.abs(apply_sensor(rgb, p, flow).astype(int) - ref).max() <= 1
    grey = np.full((200, 200, 3), 186, np.uint8)  # linear 0.5
    noisy = apply_sensor(grey, SensorParams(shot_noise=0.004, read_noise=0.0001, gamma=1.0),
                         generator=torch.Generator().manual_seed(0)).astype(float) / 255
    assert noisy.var() == pytest.approx(0.004 * 0.5 + 0.0001 + 1 / 255**2 / 12, rel=0.08)


def _blob_flow(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A moving blob with a smooth flow of a few pixels, and nothing moving elsewhere."""
    yy, xx = np.mgrid[:h, :w]
    blob = (yy - h * 0.4) ** 2 / (h * 0.2) ** 2 + (xx - w * 0.6) ** 2 / (w * 0.25) ** 2 < 1
    flow = np.zeros((h, w, 2), np.float32)
    flow[blob] = rng.normal(0, 4, 2).astype(np.float32) + rng.normal(0, 0.5, (int(blob.sum()), 2)).astype(np.float32)
    return flow


def test_motion_blur_on_the_moving_pixels_is_the_tensor_function_bit_for_bit():
    rng = np.random.default_rng(0)
    for h, w, samples in ((40, 50, 9), (33, 61, 23), (64, 64, 64)):
        x = rng.random((h, w, 3), dtype=np.float32) ** 2.2
        flow = _blob_flow(rng, h, w)
        flow[0, 0] = (0.0, -3.0)  # a moving pixel in the corner: the border is clamped alike
        ref = motion_blur(torch.from_numpy(x).permute(2, 0, 1)[None], torch.from_numpy(flow).permute(2, 0, 1)[None],
                          samples)[0].permute(1, 2, 0).numpy()
        out = motion_blur_hwc(x.copy(), flow, samples)
        assert np.array_equal(out, ref)
        assert not np.array_equal(out, x)
    still = rng.random((8, 8, 3), dtype=np.float32)
    assert np.array_equal(motion_blur_hwc(still.copy(), np.zeros((8, 8, 2), np.float32)), still)
    with pytest.raises(ValueError, match="flow must have shape"):
        motion_blur_hwc(still, np.zeros((8, 7, 2), np.float32))


def test_vignetting_gain_per_channel_is_the_field():
    field = vignetting_field(48, 64, 0.35, (80, 48))[0, 0].numpy()
    gain = vignetting_gain_hwc(48, 64, 0.35, (80, 48))
    assert gain.shape == (48, 64, 3) and gain.dtype == np.float32
    assert all(np.array_equal(gain[..., c], field) for c in range(3))


def _broadcast_chain(rgb, p: SensorParams, flow, sensor, generator) -> np.ndarray:
    """The camera chain as it was written before its OpenCV pointwise steps: numpy broadcasts over the
    channels, the tensor motion blur over the moving pixels' box (the reference for the bytes)."""
    x = _DECODE_LUT[rgb]
    if p.defocus_px > 0:
        x = cv2.filter2D(x, -1, disc_kernel(p.defocus_px).numpy(), borderType=cv2.BORDER_REFLECT_101)
    if p.motion > 0 and flow is not None:
        samples = int(min(64, max(9, np.ceil(float(np.abs(flow).max())))))
        f = torch.from_numpy(flow).permute(2, 0, 1)[None]
        x = motion_blur(torch.from_numpy(x).permute(2, 0, 1)[None], f, samples)[0].permute(1, 2, 0).numpy().copy()
    if p.exposure_ev:
        x = np.clip(x * np.float32(2.0 ** p.exposure_ev), 0.0, 1.0)
    if p.gains != (1.0, 1.0, 1.0):
        x = np.clip(x * np.asarray(p.gains, np.float32), 0.0, 1.0)
    if p.vignetting:
        x = x * vignetting_field(x.shape[0], x.shape[1], p.vignetting, sensor)[0, 0].numpy()[..., None]
    if p.shot_noise > 0 or p.read_noise > 0:
        sigma = np.sqrt(np.maximum(x, 0.0) * np.float32(p.shot_noise) + np.float32(p.read_noise))
        x = x + sigma * torch.randn(x.shape, generator=generator).numpy()
    return cv2.convertScaleAbs(cv2.pow(np.clip(x, _BLACK, 1.0), 1.0 / p.gamma), alpha=255.0)  # unchanged steps


def test_the_camera_chain_is_its_broadcast_form_bit_for_bit():
    """Every step of apply_sensor before the JPEG (exposure, white balance and vignetting clips, noise from
    the same generator, motion blur) against the plain numpy/tensor form of the same operations."""
    rng = np.random.default_rng(1)
    rgb = (_photo(5, 72)[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    flow = _blob_flow(rng, 72, 72)
    for p in (SensorParams(exposure_ev=0.7, gains=(1.25, 1.0, 0.8), vignetting=0.45, defocus_px=1.3, gamma=2.4,
                           shot_noise=0.008, read_noise=0.0004, motion=0.1),
              SensorParams(exposure_ev=-0.9, gains=(0.85, 1.0, 1.2), gamma=1.8, shot_noise=0.002),
              SensorParams(vignetting=0.3, read_noise=0.0005, motion=0.2)):
        out = apply_sensor(rgb, p, flow, (96, 72), torch.Generator().manual_seed(3))
        ref = _broadcast_chain(rgb, p, flow, (96, 72), torch.Generator().manual_seed(3))
        assert np.abs(out.astype(int) - ref.astype(int)).max() == 0, p
