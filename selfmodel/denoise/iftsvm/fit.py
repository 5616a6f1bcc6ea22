"""Fit the IFT-SVM-guided filters on scenes with known clean images, score them, save them.

    python -m selfmodel.denoise.iftsvm.fit                          # writes selfmodel/denoise/weights/*.pt
    python -m selfmodel.denoise.iftsvm.fit images=48 report=true out=/tmp/w

writes ``nlm_iftsvm.pt`` and ``median_iftsvm.pt`` into ``out`` (atomically). Every argument is a Hydra override
of ``conf/fit.yaml`` (``out``, ``images``, ``seed``, ``scenes``, ``report``); a bad one is one line on stderr
and exit status 2. Training images come from :mod:`selfmodel.denoise.iftsvm.scenes`: renders of the simulated
arm (``scenes=arm``) or drawn robot-like scenes (``scenes=synthetic``, no OpenGL). ``report=true`` also scores
the fitted filters against their single-filter baselines on held-out scenes and prints the table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import DictConfig

from selfmodel.base.checks import check_odd
from selfmodel.base.commands import compose_command, positive_option, run_command
from selfmodel.corrupt.noise import gaussian_noise, salt_and_pepper
from selfmodel.denoise.iftsvm.blend import blend_weight
from selfmodel.denoise.iftsvm.features import IMPULSE_FEATURES, box_filter, flatten_features, impulse_features
from selfmodel.denoise.iftsvm.guided_nlm import MODEL_NAME as NLM_MODEL
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.iftsvm.scenes import arm_scenes, robot_scenes
from selfmodel.denoise.iftsvm.svm import IFTSVM, save_fitted
from selfmodel.denoise.iftsvm.switching_median import MODEL_NAME as MEDIAN_MODEL
from selfmodel.denoise.iftsvm.switching_median import (
    IFTSVMSwitchingMedian,
    adaptive_replacement,
    impulse_probability,
)
from selfmodel.denoise.median import median_filter
from selfmodel.denoise.nlm import nlm
from selfmodel.metrics.image import mask_scores, psnr, ssim
from selfmodel.segment.color import color_threshold_mask

SCENES = {"arm": arm_scenes, "synthetic": robot_scenes}


# ------------------------------------------------------------------------------------------------ NLM guide
def nlm_training_set(model: IFTSVMGuidedNLM, clean: torch.Tensor, sigmas: list[float],
                     generator: torch.Generator, window: int = 9) -> dict[str, torch.Tensor]:
    """Run the NLM pair on noisy copies of ``clean`` (sigma cycled over ``sigmas``) and score every pixel.

    ``score_clean`` > 0 where the weak output has the lower squared error against the clean image over a
    window×window neighbourhood; ``score_sure`` > 0 where its windowed SURE is lower (needs no clean image).
    Both are in units of σ² and their magnitude says how much is at stake.
    """
    check_odd("label window", window, minimum=9)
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
    bf1 = float(mask_scores(color_threshold_mask(out.clamp(0, 1)), mask)["boundary_f1"])
    return float(psnr(out.clamp(0, 1), clean).mean()), float(ssim(out.clamp(0, 1), clean).mean()), bf1


Add = Callable[[str, list[torch.Tensor]], None]


def _nlm_rows(add: Add, clean: torch.Tensor, tests: list, seed: int, g: torch.Generator) -> None:
    """Rows of the guided NLM at σ = 25: the noisy input, single h, the oracle choice, each guide variant."""
    unfitted = IFTSVMGuidedNLM(weights=None)
    tr = nlm_training_set(unfitted, clean, [15.0, 25.0, 35.0], g)
    te = [nlm_training_set(unfitted, c, [25.0], torch.Generator().manual_seed(seed + 9 + k))
          for k, (c, _) in enumerate(tests)]
    add("noisy σ=25", [t["noisy"] for t in te])
    singles = {f: [nlm(t["noisy"], 25.0 * f, 5, 11, 25.0) for t in te] for f in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)}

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


def _median_rows(add: Add, clean: torch.Tensor, tests: list, seed: int) -> None:
    """Rows of the switching median at p = 0.1 and 0.3 beside the plain medians and an ideal detector."""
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


def report(scenes: str = "arm", n_train: int = 24, n_test: int = 12, seed: int = 0) -> list[tuple]:
    """Score the guided filters against their single-filter baselines on held-out scenes; print a table.

    Rows are (name, PSNR, SSIM, boundary F1) on a white-background test set and (PSNR, SSIM) on a clutter
    test set; NLM at σ = 25, the switching median at p = 0.1 and 0.3. Boundary F1 is that of FFKSM's colour
    threshold, which only means something on the white set.
    """
    g = torch.Generator().manual_seed(seed)
    make = SCENES[scenes]
    clean, _ = make(n_train, g)
    tests = [make(n_test, torch.Generator().manual_seed(seed + 1 + k), clutter=float(k)) for k in (0, 1)]
    rows: list[tuple] = []

    def add(name: str, outs: list[torch.Tensor]) -> None:
        (c0, m0), (c1, m1) = tests
        rows.append((name, *_scores(outs[0], c0, m0), *_scores(outs[1], c1, m1)[:2]))

    _nlm_rows(add, clean, tests, seed, g)
    _median_rows(add, clean, tests, seed)
    print("| filter | PSNR white | SSIM white | boundary F1 white | PSNR clutter | SSIM clutter |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | " + " | ".join(f"{v:.3f}" for v in r[1:]) + " |")
    return rows


def fit(argv: list[str]) -> list[Path]:
    """Fit both filters as the arguments (overrides of ``conf/fit.yaml``) say; returns the files written."""
    return fit_config(compose_command("fit", argv)[0])


def fit_config(cfg: DictConfig) -> list[Path]:
    """Fit both filters as the composed ``conf/fit.yaml`` says; returns the files written."""
    images, seed = int(positive_option(cfg, "images", int)), int(cfg.seed)
    if images < 2:
        raise ValueError(f"images must be >= 2, got {images}")
    if cfg.scenes not in SCENES:
        raise ValueError(f"scenes must be one of {list(SCENES)}, got {cfg.scenes!r}")
    if not isinstance(cfg.report, bool):
        raise ValueError(f"report must be true or false, got {cfg.report!r}")
    g = torch.Generator().manual_seed(seed)
    torch.set_num_threads(min(2, torch.get_num_threads()))
    clean, _ = SCENES[cfg.scenes](images, g)
    out = Path(str(cfg.out))
    nlm_model = fit_nlm_guide(clean, [15.0, 25.0, 35.0], g)
    written = [save_nlm_guide(nlm_model, out / "nlm_iftsvm.pt")]
    print("wrote", written[-1])
    med_model = fit_impulse_detector(clean, [0.05, 0.1, 0.2, 0.3, 0.4], g)
    written.append(save_fitted(med_model, out / "median_iftsvm.pt", MEDIAN_MODEL, {}))
    print("wrote", written[-1])
    if cfg.report:
        report(cfg.scenes, images, seed=seed)
    return written


def main(argv: list[str] | None = None) -> int:
    """The command: fit, save (and report); 2 with one line on a user error."""
    return run_command("fit", lambda cfg, _: fit_config(cfg) and 0, argv, usage=__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
