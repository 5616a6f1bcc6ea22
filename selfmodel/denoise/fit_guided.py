"""Fit the IFT-SVM-guided filters on simulated robot images and save them.

``python -m selfmodel.denoise.fit_guided --out selfmodel/denoise/weights`` writes ``nlm_iftsvm.pt`` and
``median_iftsvm.pt`` there (atomically). Training images have known clean versions: renders of the simulated
arm (:func:`arm_scenes`, sim.arm) in front of a white wall or procedural clutter, or with ``--scenes
synthetic`` drawn robot-like scenes (:func:`robot_scenes`, no OpenGL needed). ``--report`` also scores the
fitted filters against their single-filter baselines on held-out scenes and prints the table.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch

from selfmodel.corrupt import gaussian_noise, salt_and_pepper
from selfmodel.denoise.features import IMPULSE_FEATURES, box_filter, flatten_features, impulse_features
from selfmodel.denoise.guided_nlm import MODEL_NAME as NLM_MODEL
from selfmodel.denoise.guided_nlm import IFTSVMGuidedNLM, blend_weight
from selfmodel.denoise.iftsvm import IFTSVM, save_fitted
from selfmodel.denoise.median import median_filter
from selfmodel.denoise.nlm import nlm
from selfmodel.denoise.switching_median import MODEL_NAME as MEDIAN_MODEL
from selfmodel.denoise.switching_median import (
    IFTSVMSwitchingMedian,
    adaptive_replacement,
    impulse_probability,
)
from selfmodel.metrics.image import colour_threshold_scores, psnr, ssim


def _segment_distance(px: torch.Tensor, py: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = b - a
    t = (((px - a[0]) * d[0] + (py - a[1]) * d[1]) / (d @ d).clamp_min(1e-9)).clamp(0, 1)
    return torch.hypot(px - a[0] - t * d[0], py - a[1] - t * d[1])


def robot_scenes(
    n: int, generator: torch.Generator, size: int = 100, clutter: float = 0.5
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-like test scenes with ground truth.

    A white base block at the bottom and three dark, anti-aliased links of random angles and widths (the
    movable links) in front of a white wall or, with probability ``clutter``, a procedural clutter background.

    Returns:
        images (n, 3, size, size) in [0, 1] and robot masks (n, 1, size, size) in {0, 1}.
    """
    from selfmodel.data.backgrounds import ProceduralBackground

    clutter_bg = ProceduralBackground()
    ys, xs = torch.meshgrid(
        torch.arange(size, dtype=torch.float32), torch.arange(size, dtype=torch.float32), indexing="ij"
    )
    images, masks = [], []
    for _ in range(n):
        u = torch.rand(12, generator=generator)
        use_clutter = float(u[0]) < clutter
        img = clutter_bg.sample(generator, size, size) if use_clutter else torch.ones(3, size, size)
        base_w, base_h = size * (0.18 + 0.1 * u[1]), size * (0.12 + 0.06 * u[2])
        cx = size * (0.4 + 0.2 * u[3])
        base = ((xs - cx).abs() < base_w / 2) & (ys > size - base_h)
        img = torch.where(base, torch.tensor(0.93).view(1, 1, 1) - 0.05 * (ys / size), img)
        joint = torch.stack([cx, size - base_h])
        angle = -math.pi / 2 + (float(u[4]) - 0.5) * 1.6
        robot = torch.zeros(size, size)
        for k in range(3):
            length = size * (0.22 + 0.12 * float(u[5 + k]))
            angle += (float(u[8 + k]) - 0.5) * 2.4
            end = joint + length * torch.tensor([math.cos(angle), math.sin(angle)])
            width = size * (0.035 + 0.025 * float(u[11])) * (1 - 0.2 * k)
            dist = _segment_distance(xs, ys, joint, end)
            robot = torch.maximum(robot, (width - dist + 0.5).clamp(0, 1))
            joint = end
        shade = 0.06 + 0.08 * (xs / size)
        img = img * (1 - robot) + robot * shade
        images.append(img.clamp(0, 1))
        masks.append((robot > 0.5).float()[None])
    return torch.stack(images), torch.stack(masks)


def arm_scenes(n: int, generator: torch.Generator, clutter: float = 0.5, resolution: int = 100,
               seed_offset: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Renders of the simulated arm (sim.arm) at random valid poses, composited on white or clutter.

    Returns:
        images (n, 3, R, R) in [0, 1] and robot masks (n, 1, R, R) in {0, 1}.
    """
    from selfmodel.data.backgrounds import ProceduralBackground, composite
    from sim.arm import ArmSimulator

    seed = int(torch.randint(0, 2**31, (1,), generator=generator))
    with ArmSimulator(resolution=resolution) as sim:
        r = sim.render_many(sim.sample_valid_poses(n, rng=seed))
    fg = torch.from_numpy(r.rgb).permute(0, 3, 1, 2).float() / 255.0
    geom = torch.from_numpy(r.geometry_mask)[:, None]
    bg_clutter = ProceduralBackground(seed_offset=seed_offset)
    backgrounds = []
    for _ in range(n):
        use = float(torch.rand(1, generator=generator)) < clutter
        white = torch.ones(3, resolution, resolution)
        backgrounds.append(bg_clutter.sample(generator, resolution, resolution) if use else white)
    images = composite(fg, geom, torch.stack(backgrounds))
    return images.clamp(0, 1), torch.from_numpy(r.robot_mask)[:, None].float()


# ------------------------------------------------------------------------------------------------ NLM guide
def nlm_training_set(model: IFTSVMGuidedNLM, clean: torch.Tensor, sigmas: list[float],
                     generator: torch.Generator, window: int = 9) -> dict[str, torch.Tensor]:
    """Run the NLM pair on noisy copies of ``clean`` (sigma cycled over ``sigmas``) and score every pixel.

    ``score_clean`` > 0 where the weak output has the lower squared error against the clean image over a
    window×window neighbourhood; ``score_sure`` > 0 where its windowed SURE is lower (needs no clean image).
    Both are in units of σ² and their magnitude says how much is at stake.
    """
    if window < 9 or window % 2 == 0:
        raise ValueError(f"label window must be odd and >= 9, got {window}")
    keys = ("noisy", "low", "high", "features", "score_clean", "score_sure")
    out: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    for i in range(len(clean)):
        s = sigmas[i % len(sigmas)]
        c = clean[i : i + 1]
        y = gaussian_noise(c, s, generator)
        with torch.no_grad():
            p = model.pair(y, s)
        err_low = box_filter(((p["low"] - c) ** 2).mean(1, keepdim=True), window)
        err_high = box_filter(((p["high"] - c) ** 2).mean(1, keepdim=True), window)
        for k in ("low", "high", "features"):
            out[k].append(p[k])
        out["noisy"].append(y)
        out["score_clean"].append((err_high - err_low) / (s / 255.0) ** 2)
        out["score_sure"].append((p["sure_high"] - p["sure_low"]) / (s / 255.0) ** 2)
    return {k: torch.cat(v) for k, v in out.items()}


def draw_pixels(features: torch.Tensor, score: torch.Tensor, n: int, generator: torch.Generator,
                flip: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw n training rows with probability ∝ |score|, label sign(score) (+1: weak filter better).

    ``flip`` flips that share of the labels at random (the label-noise study).
    """
    if not 0.0 <= flip < 0.5:
        raise ValueError(f"flip must be in [0, 0.5), got {flip}")
    X = flatten_features(features)
    s = flatten_features(score).squeeze(1)
    idx = torch.multinomial(s.abs() + 1e-12, n, replacement=False, generator=generator)
    y = torch.where(s[idx] > 0, 1, -1)
    if flip > 0:
        y = torch.where(torch.rand(n, generator=generator) < flip, -y, y)
    return X[idx], y


def guide_probability(model: IFTSVMGuidedNLM, data: dict[str, torch.Tensor]) -> torch.Tensor:
    """The classifier's p₊ (n, 1, H, W) on the features of a training/test set."""
    B, _, H, W = data["low"].shape
    with torch.no_grad():
        return model.svm.predict_proba(flatten_features(data["features"])).view(B, 1, H, W)


def calibrate_blend(model: IFTSVMGuidedNLM, data: dict[str, torch.Tensor], clean: torch.Tensor) -> None:
    """Set sharpness and bias to the grid point with the lowest MSE of the blend against ``clean``."""
    p = guide_probability(model, data)
    best = (math.inf, 1.0, 0.0)
    for sharp in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        for bias in (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0):
            w = blend_weight(p, torch.tensor(sharp), torch.tensor(bias))
            loss = float(((w * data["low"] + (1 - w) * data["high"] - clean) ** 2).mean())
            if loss < best[0]:
                best = (loss, sharp, bias)
    model.sharpness.data.fill_(best[1])
    model.bias.data.fill_(best[2])


def fit_guide_on(data: dict[str, torch.Tensor], clean: torch.Tensor, generator: torch.Generator,
                 label: str = "clean", fuzzy: bool = True, flip: float = 0.0, n_pixels: int = 2000,
                 reduced: int = 300) -> IFTSVMGuidedNLM:
    """Fit the guide on a set from :func:`nlm_training_set`.

    label "clean" uses ``score_clean`` and calibrates the blend against the clean images; "sure" uses
    ``score_sure`` and keeps the plain soft output (sharpness 1, bias 0), so it never looks at a clean image.
    """
    if label not in ("clean", "sure"):
        raise ValueError(f"label must be 'clean' or 'sure', got {label!r}")
    model = IFTSVMGuidedNLM(weights=None)
    X, y = draw_pixels(data["features"], data[f"score_{label}"], n_pixels, generator, flip)
    model.svm = IFTSVM(kernel="rbf", fuzzy=fuzzy, reduced=reduced).fit(X, y)
    if label == "clean":
        calibrate_blend(model, data, clean)
    return model


def fit_nlm_guide(clean: torch.Tensor, sigmas: list[float], generator: torch.Generator, **kwargs
                  ) -> IFTSVMGuidedNLM:
    """Fit an :class:`IFTSVMGuidedNLM` on clean images (n, 3, H, W) corrupted at ``sigmas`` (0–255)."""
    data = nlm_training_set(IFTSVMGuidedNLM(weights=None), clean, sigmas, generator)
    return fit_guide_on(data, clean, generator, **kwargs)


def save_nlm_guide(model: IFTSVMGuidedNLM, path: str | Path) -> Path:
    return save_fitted(model, path, NLM_MODEL, model.pair_config())


# ------------------------------------------------------------------------------------------- impulse detector
def impulse_training_set(clean: torch.Tensor, ps: list[float], generator: torch.Generator, n_pixels: int
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Salt-and-pepper copies of ``clean`` at densities ``ps`` (cycled) and n_pixels labelled feature rows.

    Label +1 marks a visible impulse (the pixel moved by > 0.1). Half the rows are impulses; the other half
    are, in equal shares, near-extreme image pixels (the white wall, the dark links), any image pixels, and
    image pixels drawn in proportion to what replacing them by their median would cost (edges, texture).

    Returns:
        noisy images (n, C, H, W), rows X (n_pixels, F), labels y (n_pixels,).
    """
    noisy = torch.cat([salt_and_pepper(c[None], ps[i % len(ps)], generator) for i, c in enumerate(clean)])
    impulse = (noisy - clean).abs().amax(dim=1, keepdim=True) > 0.1
    rep = adaptive_replacement(noisy, impulse, torch.ones_like(impulse))
    cost = flatten_features(((rep - clean) ** 2).mean(dim=1, keepdim=True)).squeeze(1)
    X = flatten_features(impulse_features(noisy))
    lab = impulse.flatten()
    extreme = X[:, IMPULSE_FEATURES.index("extremeness")] < 0.02
    weights = (lab.float(), (~lab & extreme).float(), (~lab).float(), (~lab).float() * cost)
    k = n_pixels // 6
    shares = (n_pixels - 3 * k, k, k, k)
    rows, labels = [], []
    for w, n, sign in zip(weights, shares, (1, -1, -1, -1), strict=True):
        if float(w.sum()) <= 0:
            continue
        pick = torch.multinomial(w, n, replacement=True, generator=generator)
        rows.append(X[pick])
        labels.append(torch.full((n,), sign))
    return noisy, torch.cat(rows), torch.cat(labels)


def fit_impulse_detector(clean: torch.Tensor, ps: list[float], generator: torch.Generator, fuzzy: bool = True,
                         n_pixels: int = 2000, reduced: int = 300) -> IFTSVMSwitchingMedian:
    """Fit an :class:`IFTSVMSwitchingMedian` on clean images (n, 3, H, W) corrupted at densities ``ps``."""
    model = IFTSVMSwitchingMedian(weights=None)
    noisy, X, y = impulse_training_set(clean, ps, generator, n_pixels)
    model.svm = IFTSVM(kernel="rbf", fuzzy=fuzzy, reduced=reduced).fit(X, y)
    with torch.no_grad():
        p = impulse_probability(noisy, model.svm)
        rep = adaptive_replacement(noisy, p > model.threshold, p > model.candidate)
        best = (math.inf, 1.0, 0.0)
        for sharp in (1.0, 2.0, 4.0, 8.0, 16.0):
            for bias in (-2.0, -1.0, 0.0, 1.0, 2.0):
                w = blend_weight(p, torch.tensor(sharp), torch.tensor(bias))
                loss = float(((noisy + w * (rep - noisy) - clean) ** 2).mean())
                if loss < best[0]:
                    best = (loss, sharp, bias)
    model.sharpness.data.fill_(best[1])
    model.bias.data.fill_(best[2])
    return model


# ----------------------------------------------------------------------------------------------- the report
def _scores(out: torch.Tensor, clean: torch.Tensor, mask: torch.Tensor) -> tuple[float, float, float]:
    bf1 = float(colour_threshold_scores(out.clamp(0, 1), mask)["boundary_f1"])
    return float(psnr(out.clamp(0, 1), clean).mean()), float(ssim(out.clamp(0, 1), clean).mean()), bf1


def report(scenes: str = "arm", n_train: int = 24, n_test: int = 12, seed: int = 0) -> list[tuple]:
    """Score the guided filters against their single-filter baselines on held-out scenes; print a table.

    Rows are (name, PSNR, SSIM, boundary F1) on a white-background test set and (PSNR, SSIM) on a clutter
    test set; NLM at σ = 25, the switching median at p = 0.1 and 0.3. Boundary F1 is that of FFKSM's colour
    threshold, which only means something on the white set.
    """
    g = torch.Generator().manual_seed(seed)
    make = arm_scenes if scenes == "arm" else robot_scenes
    clean, _ = make(n_train, g)
    tests = [make(n_test, torch.Generator().manual_seed(seed + 1 + k), clutter=float(k)) for k in (0, 1)]
    rows: list[tuple] = []

    def add(name: str, outs: list[torch.Tensor]) -> None:
        (c0, m0), (c1, m1) = tests
        rows.append((name, *_scores(outs[0], c0, m0), *_scores(outs[1], c1, m1)[:2]))

    unfitted = IFTSVMGuidedNLM(weights=None)
    tr = nlm_training_set(unfitted, clean, [15.0, 25.0, 35.0], g)
    te = [nlm_training_set(unfitted, c, [25.0], torch.Generator().manual_seed(seed + 9 + k))
          for k, (c, _) in enumerate(tests)]
    add("noisy σ=25", [t["noisy"] for t in te])
    singles = {}
    for f in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0):
        singles[f] = [nlm(t["noisy"], 25.0 * f, 5, 11, 25.0) for t in te]
    def mean_psnr(outs: list[torch.Tensor]) -> float:
        return sum(float(psnr(o, c).mean()) for o, (c, _) in zip(outs, tests, strict=True))

    best = max(singles, key=lambda f: mean_psnr(singles[f]))
    for f in (0.5, best, 1.0):
        add(f"NLM h={f}σ" + (" (best single)" if f == best else ""), singles[f])
    for t in te:
        t["oracle"] = torch.where(t["score_clean"] > 0, t["low"], t["high"])
    add("oracle 9×9 choice", [t["oracle"] for t in te])
    for label in ("clean", "sure"):
        for flip in (0.0, 0.2, 0.35):
            for fuzzy in (True, False):
                m = fit_guide_on(tr, clean, torch.Generator().manual_seed(seed + 3), label, fuzzy, flip)
                outs = []
                for t in te:
                    w = blend_weight(guide_probability(m, t), m.sharpness.detach(), m.bias.detach())
                    outs.append(w * t["low"] + (1 - w) * t["high"])
                add(f"guided {label} labels, flip {flip:.2f}, {'fuzzy' if fuzzy else 'plain TSVM'}", outs)
    for fuzzy in (True, False):
        med = fit_impulse_detector(clean, [0.05, 0.1, 0.2, 0.3, 0.4], torch.Generator().manual_seed(seed + 4),
                                   fuzzy=fuzzy)
        for p in (0.1, 0.3):
            noisy = [salt_and_pepper(c, p, torch.Generator().manual_seed(seed + 5)) for c, _ in tests]
            if fuzzy:
                add(f"s&p p={p} noisy", noisy)
                add(f"median 3×3 p={p}", [median_filter(y, 3) for y in noisy])
                add(f"median 5×5 p={p}", [median_filter(y, 5) for y in noisy])
                ideal = []
                for y, (c, _) in zip(noisy, tests, strict=True):
                    imp = (y - c).abs().amax(dim=1, keepdim=True) > 0.1
                    ideal.append(adaptive_replacement(y, imp, imp))
                add(f"ideal detector p={p}", ideal)
            with torch.no_grad():
                add(f"IF-SVM switching p={p}, {'fuzzy' if fuzzy else 'plain TSVM'}", [med(y) for y in noisy])
    print("| filter | PSNR white | SSIM white | boundary F1 white | PSNR clutter | SSIM clutter |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | " + " | ".join(f"{v:.3f}" for v in r[1:]) + " |")
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="selfmodel/denoise/weights", help="folder for the fitted model files")
    ap.add_argument("--images", type=int, default=24, help="training scenes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenes", choices=("arm", "synthetic"), default="arm", help="sim.arm renders or drawn")
    ap.add_argument("--report", action="store_true", help="also score the filters on held-out scenes")
    args = ap.parse_args(argv)
    if args.images < 2:
        raise ValueError(f"--images must be >= 2, got {args.images}")
    g = torch.Generator().manual_seed(args.seed)
    torch.set_num_threads(min(2, torch.get_num_threads()))
    clean, _ = (arm_scenes if args.scenes == "arm" else robot_scenes)(args.images, g)
    out = Path(args.out)
    nlm_model = fit_nlm_guide(clean, [15.0, 25.0, 35.0], g)
    print("wrote", save_nlm_guide(nlm_model, out / "nlm_iftsvm.pt"))
    med_model = fit_impulse_detector(clean, [0.05, 0.1, 0.2, 0.3, 0.4], g)
    print("wrote", save_fitted(med_model, out / "median_iftsvm.pt", MEDIAN_MODEL, {}))
    if args.report:
        report(args.scenes, args.images, seed=args.seed)


if __name__ == "__main__":
    main()
