"""Benchmark: our differentiable filters beside their reference libraries on the same corrupted robot images.

    .venv/bin/python bench/denoise.py                   # 64 images per cell, every level
    .venv/bin/python bench/denoise.py --quick           # 16 images, lowest and highest level per corruption
    .venv/bin/python bench/denoise.py --calibrate-blur  # re-measure estimate.BLUR_CALIBRATION

Images: the simulated arm (``sim.arm.ArmSimulator``) on white and on procedural clutter, quantised to 8 bits
like a camera; synthetic dark bars when the simulator cannot render. For each corruption level it prints PSNR,
SSIM, boundary F1 of the FFKSM colour-threshold mask, images/s over the whole batch (the fastest of up to 5
runs within a second, :func:`timed`), and ours − reference (dB) and ours / reference (speed); then the confusion
matrix of ``denoise=auto``'s detector over the grid.
Timings on a shared machine are indicative only (on an oversubscribed machine use one thread: torch's
threads spin-wait), nothing here asserts them.

What each side gets (docs/denoise.md): the references are given the true level (Wiener the true PSF, NLM the
true σ); ours estimates σ for NLM. NLM is compared with scikit-image twice: at the settings of its docs'
example (5×5 patches, distance 6, h = 0.8σ) and at ours (3×3 patches, distance 6 = our 13×13 search, our h);
OpenCV at its defaults (7×7 template, 21×21 search, h = 0.75σ: its h is on 8-bit values). Our NLM also undoes
the clipping bias of its averages (``declip``); the references average the clipped pixels as they are. The
blind Wiener is a separate row against the same known-PSF reference; the IFT-SVM switching median (``auto``'s
salt-and-pepper filter) is a row against OpenCV's median. The "auto PSNR" column is ``denoise=auto`` as
configured, whose NLM searches 7×7 (the masks rule out wider windows: ``bench/nlm_window.py``), so on
Gaussian rows it reads 1–2 dB below the 13×13 NLM rows.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import torch
from kornia.filters import median_blur
from rich.console import Console
from rich.table import Table
from skimage.restoration import denoise_nl_means, wiener

from selfmodel.background.composited import ProceduralBackground, composite
from selfmodel.corrupt.noise import CORRUPTIONS, gaussian_blur, gaussian_kernel2d, gaussian_noise, salt_and_pepper
from selfmodel.denoise import NLM, Median, Wiener
from selfmodel.denoise.auto import AutoDenoiser
from selfmodel.denoise.detect import detect_corruption
from selfmodel.denoise.estimate import BLUR_CALIBRATION, blur_calibration
from selfmodel.denoise.iftsvm.guided_nlm import IFTSVMGuidedNLM
from selfmodel.denoise.iftsvm.switching_median import IFTSVMSwitchingMedian
from selfmodel.metrics.image import boundary_f1, psnr, ssim
from selfmodel.segment.color import color_threshold_mask
from sim.arm import ArmSimulator, sample_valid_poses
from tests.denoise._images import robot_like  # the synthetic fallback (run from the repository root)
from timing import timed  # bench/timing.py: the script's own folder is on sys.path

LEVELS = {"blur": (1.0, 1.5, 2.0, 3.0), "sp": (0.02, 0.1, 0.2, 0.3), "gauss": (10.0, 25.0, 35.0, 50.0)}
QUICK_LEVELS = {"blur": (1.0, 3.0), "sp": (0.02, 0.3), "gauss": (10.0, 50.0)}


def robot_images(n: int, clutter: bool, seed: int) -> tuple[torch.Tensor, torch.Tensor, str]:
    """(n, 3, 100, 100) clean images, (n, 1, 100, 100) robot masks, and where they came from."""
    try:
        sim = ArmSimulator(resolution=100)
        r = sim.render_many(sample_valid_poses(n, rng=seed))
        rgb = torch.from_numpy(r.rgb).permute(0, 3, 1, 2).float() / 255
        mask = torch.from_numpy(r.robot_mask)[:, None].float()
        geom = torch.from_numpy(r.geometry_mask)[:, None].float()
        if clutter:
            g = torch.Generator().manual_seed(seed)
            bg = ProceduralBackground()
            rgb = composite(rgb, geom, torch.stack([bg.sample(g, 100, 100) for _ in range(n)]))
        return rgb, mask, "sim.arm"
    except Exception as e:  # no GL, no simulator: still benchmark on synthetic bars
        x, m = robot_like(n, clutter, seed, size=100)
        return x, m, f"synthetic ({type(e).__name__})"


def corrupt(x: torch.Tensor, kind: str, level: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    y = {
        "blur": lambda: gaussian_blur(x, level),
        "sp": lambda: salt_and_pepper(x, level, g),
        "gauss": lambda: gaussian_noise(x, level, g),
        "none": lambda: x,
    }[kind]()
    return (y * 255).round() / 255


def _np(x: torch.Tensor) -> list[np.ndarray]:
    return [a.permute(1, 2, 0).numpy() for a in x]


def _torch(arrs: list[np.ndarray]) -> torch.Tensor:
    return torch.stack([torch.from_numpy(np.ascontiguousarray(a)).float().permute(2, 0, 1) for a in arrs])


def ref_median(y: torch.Tensor, k: int = 3) -> torch.Tensor:
    u8 = [(a * 255).round().astype(np.uint8) for a in _np(y)]
    return _torch([cv2.medianBlur(a, k) / 255.0 for a in u8])


def ref_unfold_median(y: torch.Tensor, k: int = 3) -> torch.Tensor:
    """kornia 0.8's median_blur: unfold every window, then ``torch.median`` (reflect border here)."""
    B, C, H, W = y.shape
    p = torch.nn.functional.pad(y, (k // 2,) * 4, mode="reflect").reshape(B * C, 1, H + k - 1, W + k - 1)
    return torch.nn.functional.unfold(p, k).median(dim=1).values.reshape(B, C, H, W)


def ref_cv2_nlm(y: torch.Tensor, sigma: float, patch: int = 7, search: int = 21) -> torch.Tensor:
    h = 0.75 * sigma
    u8 = [(a * 255).round().astype(np.uint8) for a in _np(y)]
    return _torch([cv2.fastNlMeansDenoisingColored(a, None, h, h, patch, search) / 255.0 for a in u8])


def ref_sk_nlm(y: torch.Tensor, sigma: float, patch: int = 5, h: float | None = None) -> torch.Tensor:
    """scikit-image NLM with the true σ; h (0–255) defaults to its docs' 0.8σ; patch distance 6 (13×13)."""
    s = sigma / 255
    h = 0.8 * s if h is None else h / 255
    return _torch(
        [
            denoise_nl_means(
                a.astype(np.float64),
                h=h,
                sigma=s,
                patch_size=patch,
                patch_distance=6,
                channel_axis=-1,
                fast_mode=True,
            )
            for a in _np(y)
        ]
    )


def ref_sk_nlm_ours(y: torch.Tensor, sigma: float) -> torch.Tensor:
    """scikit-image NLM at our settings: 3×3 patches and our h for the true σ."""
    m = NLM()
    return ref_sk_nlm(y, sigma, patch=m.patch_size, h=float(m.strength(torch.tensor(sigma)).detach()))


def ref_sk_wiener(y: torch.Tensor, sigma: float) -> torch.Tensor:
    psf = gaussian_kernel2d(sigma).double().numpy()
    out = [np.stack([wiener(a[..., c].astype(np.float64), psf, 0.005) for c in range(3)], -1) for a in _np(y)]
    return _torch([np.clip(o, 0, 1) for o in out])


def calibrate_blur(n: int = 48) -> None:
    """Print :data:`selfmodel.denoise.estimate.BLUR_CALIBRATION` measured on renders the benchmark never uses."""
    sigmas = BLUR_CALIBRATION[1][2:]
    clean = torch.cat([robot_images(n, clutter, seed=7 + clutter)[0] for clutter in (False, True)])
    raw = blur_calibration((clean * 255).round() / 255, sigmas)
    print("true σ:        ", ", ".join(f"{s:.3f}" for s in sigmas))
    print("measured:      ", ", ".join(f"{float(r):.3f}" for r in raw))
    print("in the table:  ", ", ".join(f"{r:.3f}" for r in BLUR_CALIBRATION[0][2:]))


def scores(out, clean, mask):
    bf1 = boundary_f1(color_threshold_mask(out.clamp(0, 1)), mask, 2)
    return float(psnr(out, clean).mean()), float(ssim(out, clean).mean()), float(bf1.mean())


#: Frames per batch of the speed table: evaluate.py's test batch (``data.eval_batch_size``).
SPEED_BATCH = 32
#: Rounds of the speed table (each filter once per round).
ROUNDS = 3


def speed_table(clean: torch.Tensor, guided, switching, auto, threads: int) -> Table:
    """Images/s of every filter on one batch as evaluate.py scores it, beside OpenCV's coloured NLM and
    scikit-image, all in this run (Gaussian σ = 25, salt-and-pepper p = 0.1, the last background's images)."""
    x = clean[:SPEED_BATCH]
    gauss, sp = corrupt(x, "gauss", 25.0, 0), corrupt(x, "sp", 0.1, 0)
    rows = [
        ("nlm_iftsvm", gauss, lambda y: guided(y)),
        ("median_iftsvm", sp, lambda y: switching(y)),
        ("auto (gauss 25)", gauss, lambda y: auto(y)),
        ("auto (sp 0.1)", sp, lambda y: auto(y)),
        ("nlm", gauss, lambda y: NLM()(y)),
        ("median", sp, lambda y: Median(3)(y)),
        ("cv2 fastNlMeansDenoisingColored 7/21", gauss, lambda y: ref_cv2_nlm(y, 25.0)),
        ("skimage nl_means 5/13", gauss, lambda y: ref_sk_nlm(y, 25.0)),
        ("cv2.medianBlur", sp, ref_median),
    ]
    # Round robin, the best of ROUNDS per filter: on a shared machine a burst of load then hits every filter
    # alike instead of whichever happened to run during it.
    speeds = {name: 0.0 for name, _, _ in rows}
    for _ in range(ROUNDS):
        for name, y, f in rows:
            speeds[name] = max(speeds[name], timed(f, y, budget_s=0.0, max_runs=1)[1])
    cv2_nlm = speeds["cv2 fastNlMeansDenoisingColored 7/21"]
    t = Table(title=f"speed: one batch of {len(x)} frames (100×100), {threads} thread(s), same run")
    for col in ("filter", "img/s", "× cv2 NLM"):
        t.add_column(col, justify="right")
    for name, v in speeds.items():
        t.add_row(name, f"{v:.1f}", f"{v / cv2_nlm:.2f}")
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 images per cell; lowest and highest level per corruption")
    ap.add_argument("-n", type=int, default=None, help="images per cell (default 64, quick 16)")
    ap.add_argument(
        "--threads", type=int, default=1, help="torch and OpenCV threads (default 1: scikit-image uses one)"
    )
    ap.add_argument("--backgrounds", default="white,clutter", help="comma list of white, clutter")
    ap.add_argument("--calibrate-blur", action="store_true", help="measure the blind blur calibration, exit")
    args = ap.parse_args()
    if args.calibrate_blur:
        calibrate_blur()
        return
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(torch.get_num_threads())  # same cores for both sides
    n = args.n or (16 if args.quick else 64)
    levels = QUICK_LEVELS if args.quick else LEVELS
    con = Console(width=200)
    auto = AutoDenoiser()
    switching = IFTSVMSwitchingMedian()
    guided = IFTSVMGuidedNLM()
    filters = {
        "blur": [
            ("wiener (known σ)", lambda y, s: Wiener(sigma=s)(y), "skimage wiener (PSF)", ref_sk_wiener),
            ("wiener (blind)", lambda y, s: Wiener()(y), "skimage wiener (PSF)", ref_sk_wiener),
        ],
        "sp": [
            ("median 3×3", lambda y, s: Median(3)(y), "cv2.medianBlur", lambda y, s: ref_median(y)),
            ("median 3×3", lambda y, s: Median(3)(y), "kornia median_blur", lambda y, s: median_blur(y, 3)),
            ("median 3×3", lambda y, s: Median(3)(y), "unfold+median", lambda y, s: ref_unfold_median(y)),
            ("switching median (IFT-SVM)", lambda y, s: switching(y), "cv2.medianBlur", lambda y, s: ref_median(y)),
        ],
        "gauss": [
            ("nlm (σ estimated)", lambda y, s: NLM()(y), "cv2 fastNlMeans 7/21", ref_cv2_nlm),
            ("nlm (σ estimated)", lambda y, s: NLM()(y), "skimage nl_means 5/13", ref_sk_nlm),
            ("nlm (σ estimated)", lambda y, s: NLM()(y), "skimage nl_means 3/13", ref_sk_nlm_ours),
            ("guided NLM (IFT-SVM)", lambda y, s: guided(y), "cv2 fastNlMeans 7/21", ref_cv2_nlm),
        ],
    }
    confusion = torch.zeros(4, 4, dtype=torch.long)
    for bi, bg in enumerate(args.backgrounds.split(",")):
        clean, mask, source = robot_images(n, bg == "clutter", seed=1000 + bi)
        table = Table(title=f"{bg} background, {n} images of {source} (100×100)")
        for col in (
            "corruption",
            "filter",
            "PSNR",
            "SSIM",
            "bF1",
            "img/s",
            "reference",
            "PSNR",
            "SSIM",
            "bF1",
            "img/s",
            "ΔdB",
            "speed×",
            "auto PSNR",
        ):
            table.add_column(col, justify="right")
        det = detect_corruption(corrupt(clean, "none", 0, 0))
        confusion[0] += torch.bincount(det.kind, minlength=4)
        false_alarms = {k: int((det.kind == i).sum()) for i, k in enumerate(CORRUPTIONS) if i}
        table.caption = f"clean images the detector calls corrupted: {false_alarms} of {n}"
        for kind, lv in levels.items():
            for li, level in enumerate(lv):
                y = corrupt(clean, kind, level, seed=li)
                noisy = scores(y, clean, mask)
                with torch.no_grad():
                    a_out, det = auto.route(y)
                confusion[CORRUPTIONS.index(kind)] += torch.bincount(det.kind, minlength=4)
                table.add_row(
                    f"{kind} {level:g}",
                    "(noisy)",
                    *(f"{v:.3f}" if i else f"{v:.2f}" for i, v in enumerate(noisy)),
                    *[""] * 9,
                )
                for name, ours, ref_name, ref in filters[kind]:
                    o, o_speed = timed(lambda z, ours=ours, level=level: ours(z, level), y)
                    r, r_speed = timed(lambda z, ref=ref, level=level: ref(z, level), y)
                    so, sr = scores(o, clean, mask), scores(r, clean, mask)
                    table.add_row(
                        "",
                        name,
                        f"{so[0]:.2f}",
                        f"{so[1]:.3f}",
                        f"{so[2]:.3f}",
                        f"{o_speed:.0f}",
                        ref_name,
                        f"{sr[0]:.2f}",
                        f"{sr[1]:.3f}",
                        f"{sr[2]:.3f}",
                        f"{r_speed:.0f}",
                        f"{so[0] - sr[0]:+.2f}",
                        f"{o_speed / r_speed:.2f}",
                        f"{float(psnr(a_out, clean).mean()):.2f}",
                    )
        con.print(table)
    con.print(speed_table(clean, guided, switching, auto, args.threads))
    cm = Table(title="denoise=auto detector: rows true, columns predicted (images)")
    cm.add_column("true \\ pred")
    for k in CORRUPTIONS:
        cm.add_column(k, justify="right")
    for i, k in enumerate(CORRUPTIONS):
        cm.add_row(k, *(str(int(v)) for v in confusion[i]))
    con.print(cm)
    con.print(f"detector accuracy (right filter): {float(confusion.diag().sum() / confusion.sum()):.3f}")


if __name__ == "__main__":
    main()
