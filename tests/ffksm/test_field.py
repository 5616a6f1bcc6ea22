import math

import torch

from selfmodel.ffksm.field import FFKSMField, rotate_into_virtual_frame
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.render import SilhouetteRenderer, ffksm_composite, nerf_composite
from selfmodel.ffksm.samplers import SphereSampler, dilate_masks, sample_pixels, sphere_segment, stratified_depths
from sim.camera import CameraSpec


def test_ffksm_layout_has_the_peer_parameter_count():
    field = FFKSMField(width=128, num_frequencies=10, virtual_frame_prior=True)
    assert sum(p.numel() for p in field.parameters()) == 83_810


def test_fused_forward_equals_the_plain_network():
    torch.manual_seed(0)
    for prior, injection in ((True, "trunk"), (False, "trunk"), (True, "every_layer"), (False, "gated")):
        field = FFKSMField(width=32, num_frequencies=4, virtual_frame_prior=prior, kinematic_injection=injection)
        for name in ("coord", "head", "gate"):  # not the zero initialisation, so that the extra paths count
            if hasattr(field, f"kin_to_{name}"):
                torch.nn.init.normal_(getattr(field, f"kin_to_{name}").weight, std=0.3)
        pts = torch.randn(3, 50, 3) * 0.2
        q = (torch.rand(3, 4) - 0.5) * math.pi
        s1, v1 = field(pts, q)
        s2, v2 = field.forward_reference(pts, q)
        torch.testing.assert_close(s1, s2, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(v1, v2, atol=1e-5, rtol=1e-5)


def test_virtual_frame_undoes_yaw_then_pitch():
    p = torch.tensor([[[0.0, 0.0, 0.1]]])
    # Yaw 90 deg then pitch 90 deg about the rotated y: the link's z axis ends up along world y.
    q = torch.tensor([[math.pi / 2, math.pi / 2, 0.0, 0.0]])
    c0, s0 = math.cos(q[0, 0]), math.sin(q[0, 0])
    c1, s1 = math.cos(q[0, 1]), math.sin(q[0, 1])
    rz = torch.tensor([[c0, -s0, 0], [s0, c0, 0], [0, 0, 1.0]])
    ry = torch.tensor([[c1, 0, s1], [0, 1.0, 0], [-s1, 0, c1]])
    world = (rz @ ry @ p[0, 0]).reshape(1, 1, 3)
    torch.testing.assert_close(rotate_into_virtual_frame(world, q), p, atol=1e-6, rtol=0)


def test_camera_rays_hit_the_projected_pixels():
    cam = CameraSpec.look_at((1, 0, 0), (0, 0, 0), (0, 0, 1), 42.0, 100, 100)
    assert abs(cam.fx - 130.25) < 0.01
    o, d = cam.rays()
    pts = o + d * 0.9
    uv, depth = cam.project(pts)
    cols, rows = torch.meshgrid(torch.arange(100) + 0.5, torch.arange(100) + 0.5, indexing="xy")
    torch.testing.assert_close(
        uv, torch.stack([cols.flatten(), rows.flatten()], -1).float(), atol=1e-3, rtol=0
    )
    # The image top row looks up (+z); the camera on +x looking at -x has +y on its right.
    assert d[0, 2] > 0 and d[0, 1] < 0


def test_sphere_segment_and_stratified_depths():
    o = torch.tensor([[1.0, 0, 0], [1.0, 0, 0]])
    d = torch.tensor([[-1.0, 0, 0], [0, 0, 1.0]])
    t0, t1, hit = sphere_segment(o, d, torch.zeros(3), 0.3, 0.6, 1.4)
    assert hit.tolist() == [True, False]
    assert abs(t0[0] - 0.7) < 1e-6 and abs(t1[0] - 1.3) < 1e-6
    t = stratified_depths(t0[:1], t1[:1], 6, jitter=False)
    assert torch.all(torch.diff(t) > 0) and t.min() > 0.7 and t.max() < 1.3


def test_importance_weights_make_an_unbiased_full_image_mean():
    g = torch.Generator().manual_seed(0)
    masks = torch.zeros(4, 1, 20, 20)
    masks[:, :, 5:8, 3:15] = 1
    loss = torch.rand(4, 400, generator=g) + masks.flatten(1) * 3  # any per-pixel loss
    est = []
    for _ in range(300):
        idx, w = sample_pixels(masks, 64, 0.5, 2, generator=g)
        est.append((w * torch.gather(loss, 1, idx)).mean())
    torch.testing.assert_close(torch.stack(est).mean(), loss.mean(), atol=0.02, rtol=0.02)


def test_composites_stay_in_unit_interval():
    sigma = torch.randn(5, 16) * 5
    vis = torch.randn(5, 16)
    assert ffksm_composite(sigma, vis).min() >= 0 and ffksm_composite(sigma, vis).max() <= 1
    t = torch.linspace(0.7, 1.3, 16).expand(5, 16)
    op = nerf_composite(sigma, t)
    assert op.min() >= 0 and op.max() <= 1 + 1e-6


def test_sampler_keeps_only_rays_through_the_workspace():
    s = SphereSampler(num_samples=8, radius=0.3, near=0.6, far=1.4)
    o = torch.tensor([[[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]]])
    d = torch.tensor([[[0, 0, 1.0], [-1.0, 0, 0], [0, 0, 1.0]]])
    samples = s(o, d, jitter=False)
    assert samples.hit.tolist() == [[False, True, False]] and samples.order.tolist() == [[1]]
    torch.testing.assert_close(samples.depths[0, 0], stratified_depths(torch.tensor(0.7), torch.tensor(1.3), 8,
                                                                       jitter=False))
    torch.testing.assert_close(samples.points[0, 0, :, 0], 1.0 - samples.depths[0, 0])
    assert samples.scatter(torch.tensor([[0.5]])).tolist() == [[0.0, 0.5, 0.0]]
    empty = s(o[:, [0, 2]], d[:, [0, 2]])
    assert empty.empty and empty.scatter(None).tolist() == [[0.0, 0.0]]


def test_module_renders_zero_outside_the_workspace_and_something_inside():
    m = FFKSMModule(field=dict(width=16, num_frequencies=2, density_bias=1.0),
                    renderer=dict(num_samples=8, workspace_radius=0.3, activation="softplus"))
    corner, centre = 0, 50 * 100 + 50  # a corner pixel misses the 0.3 m sphere; the centre pixel hits it
    out = m.render_rays(torch.zeros(1, 4), torch.tensor([[corner, centre]]), jitter=False)
    assert out[0, 0] == 0 and out[0, 1] > 0


def test_renderer_only_composites():
    sigma, vis = torch.randn(3, 5, 8), torch.randn(3, 5, 8)
    depths = torch.linspace(0.7, 1.3, 8).expand(3, 5, 8)
    r = SilhouetteRenderer(activation="softplus", train_clamp="straight_through")
    torch.testing.assert_close(r(sigma, vis, depths), ffksm_composite(sigma, vis, activation="softplus"))
    torch.testing.assert_close(r(sigma, vis, depths, clamp=False),
                               ffksm_composite(sigma, vis, clamp=False, activation="softplus"))
    torch.testing.assert_close(r(sigma, vis, depths, training=True),
                               ffksm_composite(sigma, vis, activation="softplus", straight_through=True))
    nerf = SilhouetteRenderer(mode="nerf", density_scale=50.0)
    torch.testing.assert_close(nerf(sigma, vis, depths), nerf_composite(sigma, depths, 50.0))


def test_joint_frequencies_set_the_kinematic_encoders_input_only():
    field = FFKSMField(width=16, num_frequencies=10, joint_frequencies=4)
    assert field.kin_encoder[0].in_features == 2 * (1 + 2 * 4)
    assert field.coord_encoder[0].in_features == 3 * (1 + 2 * 10)
    s, v = field(torch.randn(2, 5, 3) * 0.1, torch.zeros(2, 4))
    assert s.shape == v.shape == (2, 5)


def test_fused_forward_has_the_plain_networks_gradients():
    torch.manual_seed(1)
    field = FFKSMField(width=16, num_frequencies=3, joint_frequencies=2, kinematic_injection="gated")
    torch.nn.init.normal_(field.kin_to_coord.weight, std=0.3)
    torch.nn.init.normal_(field.kin_to_gate.weight, std=0.3)
    pts = torch.randn(2, 20, 3) * 0.2
    q = (torch.rand(2, 4) - 0.5) * math.pi
    grads = []
    for fn in (field.forward, field.forward_reference):
        field.zero_grad()
        s, v = fn(pts, q)
        (s.square().sum() + (v * s).sum()).backward()
        grads.append([p.grad.clone() for p in field.parameters()])
    for g1, g2 in zip(*grads, strict=True):
        torch.testing.assert_close(g1, g2, atol=1e-4, rtol=1e-4)


def test_positional_encoding_follows_its_definition():
    from selfmodel.encoding import positional_encoding

    torch.manual_seed(2)
    for n_freq, include in ((0, True), (1, True), (5, True), (3, False)):
        x = torch.randn(4, 7, 3, requires_grad=True)
        parts = [x] if include else []
        for k in range(n_freq):
            parts += [torch.sin(2**k * math.pi * x), torch.cos(2**k * math.pi * x)]
        ref = torch.cat(parts, -1) if parts else x[..., :0]
        out = positional_encoding(x, n_freq, include_input=include)
        torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
        if parts:
            (gx,) = torch.autograd.grad(out.square().sum(), x)
            (gx_ref,) = torch.autograd.grad(ref.square().sum(), x)
            torch.testing.assert_close(gx, gx_ref, atol=1e-3, rtol=1e-4)
        with torch.no_grad():  # the in-place path
            torch.testing.assert_close(positional_encoding(x, n_freq, include_input=include), ref.detach(),
                                       atol=1e-5, rtol=1e-5)


def test_mask_dilation_is_a_square_of_the_given_radius():
    m = torch.zeros(1, 1, 11, 11)
    m[0, 0, 5, 5] = 1
    m[0, 0, 0, 10] = 1
    got = dilate_masks(m, 2)[0, 0]
    want = torch.zeros(11, 11, dtype=torch.bool)
    want[3:8, 3:8] = True
    want[0:3, 8:11] = True
    assert torch.equal(got, want)


def test_straight_through_clamp_has_the_clamped_value_and_the_sums_gradient():
    sigma = torch.tensor([[3.0, 3.0], [-9.0, 0.1]], requires_grad=True)
    vis = torch.zeros(2, 2)
    st = ffksm_composite(sigma, vis, clamp=True, straight_through=True)
    torch.testing.assert_close(st, ffksm_composite(sigma, vis, clamp=True))
    (g_st,) = torch.autograd.grad(st.sum(), sigma)
    (g_raw,) = torch.autograd.grad(ffksm_composite(sigma, vis, clamp=False).sum(), sigma)
    torch.testing.assert_close(g_st, g_raw)
