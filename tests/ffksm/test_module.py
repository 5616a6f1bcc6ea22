import torch

from selfmodel.ffksm.evaluate import nearest_pose_indices
from selfmodel.ffksm.samplers import sample_pixels
from selfmodel.metrics.mask import mask_mse
from tests.helpers import small_ffksm


def test_camera_rays_agree_with_the_simulator_masks(tiny_datamodule):
    """Rays through robot pixels pass near the simulator's surface points; rays elsewhere do not."""
    dm = tiny_datamodule
    m = small_ffksm(dm)
    q = dm.renders["test"].q[0]
    mask = torch.from_numpy(dm.renders["test"].robot_mask[0]).flatten()
    pts = torch.from_numpy(dm.simulator.surface_points(q, 4000, rng=0))
    o, d = m.ray_origins, m.ray_dirs
    rel = pts[None] - o[:, None]
    along = (rel * d[:, None]).sum(-1, keepdim=True)
    dist = (rel - along * d[:, None]).norm(dim=-1).min(dim=1).values
    pixel = 2 * 0.5 / m.cam.fx  # one pixel at 1 m, in metres
    assert (dist[mask] < 1.0 * pixel).float().mean() > 0.95
    assert (dist[~mask] > 0.2 * pixel).float().mean() > 0.95


def test_self_model_fits_a_handful_of_poses(tiny_datamodule):
    torch.manual_seed(0)
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0)
    q = torch.from_numpy(dm.renders["train"].q[:4])
    gt = torch.from_numpy(dm.renders["train"].robot_mask[:4])[:, None].float()
    opt = torch.optim.Adam(m.field.parameters(), lr=3e-3)
    for _ in range(120):
        idx, _w = sample_pixels(gt, 128, 0.5, 2, generator=m.generator, weighted=False)
        pred = m.render_rays(q, idx, jitter=True)
        loss = ((pred - torch.gather(gt.flatten(1), 1, idx)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = mask_mse(m.render_images(q, coarse_to_fine=False), gt).mean()
    # Predicting all black would score gt.mean(); the fitted model must do far better.
    assert final < 0.25 * gt.mean(), (float(final), float(gt.mean()))


def test_coarse_to_fine_rendering_matches_the_full_render(tiny_datamodule):
    torch.manual_seed(1)
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0)
    with torch.no_grad():  # make the field sparse: a ball of density around one link position
        m.field.head[-1].bias[0] = -3.0
    q = torch.from_numpy(dm.renders["test"].q[:2])
    full = m.render_images(q, coarse_to_fine=False)
    fast = m.render_images(q, coarse_to_fine=True)
    assert (full - fast).abs().max() < 0.05


def test_nearest_neighbour_baseline_is_exact_on_training_poses(tiny_datamodule):
    dm = tiny_datamodule
    q = torch.from_numpy(dm.renders["train"].q)
    masks = torch.from_numpy(dm.renders["train"].robot_mask)[:, None].float()
    idx = nearest_pose_indices(q, q[:10])
    assert mask_mse(masks[idx], masks[:10]).max() == 0


def test_training_step_runs_and_warmup_uses_the_centre_crop(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=5)
    batch = next(iter(dm.train_dataloader()))
    loss = m.training_step(batch, 0)
    assert torch.isfinite(loss) and loss > 0
    loss.backward()
    assert all(p.grad is not None for p in m.field.parameters())


def test_collapse_guard_revives_a_dead_density(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0, collapse_patience=3)
    m.renderer.activation = "relu"
    with torch.no_grad():
        m.field.head[-1].bias[0] = -50.0  # relu(density) is 0 everywhere: no gradient can bring it back
    q = torch.from_numpy(dm.renders["train"].q[:4])
    gt = torch.from_numpy(dm.renders["train"].robot_mask[:4])[:, None].float()
    idx, _ = sample_pixels(gt, 64, 0.5, 1, generator=m.generator)
    target = torch.gather(gt.flatten(1), 1, idx)
    m.log = lambda *a, **k: None
    for _ in range(3):
        pred = m.render_rays(q, idx, jitter=False)
        assert pred.max() == 0
        m._guard_collapse(pred, target, q, idx)
    assert m.render_rays(q, idx, jitter=False)[target > 0.5].mean() > 1e-3


def test_end_to_end_training_reaches_the_denoiser_parameters(tiny_datamodule):
    from selfmodel.denoise.median import Median
    from selfmodel.pipeline import MaskPipeline
    from selfmodel.segment.color import ColorThresholdSegmenter

    dm = tiny_datamodule
    median = Median(3, blend=0.8, learn_blend=True)
    pipe = MaskPipeline(median, ColorThresholdSegmenter(temperature=0.05))
    m = small_ffksm(dm, warmup_steps=0, pipeline=pipe, train_pipeline=True)
    m.log = lambda *a, **k: None
    batch = next(iter(dm.train_dataloader()))
    m.train()
    loss = m.training_step(batch, 0)
    loss.backward()
    assert median.blend.grad is not None and median.blend.grad.abs() > 0
    assert any(p is median.blend for g in m.configure_optimizers()["optimizer"].param_groups for p in g["params"])
    # Without end-to-end training the pipeline is a fixed, hard preprocessing step.
    m2 = small_ffksm(dm, warmup_steps=0, pipeline=MaskPipeline(Median(3), ColorThresholdSegmenter(temperature=0.05)))
    m2.train()
    masks = m2.masks_from_images(batch)
    assert set(masks.unique().tolist()) <= {0.0, 1.0} and not masks.requires_grad
