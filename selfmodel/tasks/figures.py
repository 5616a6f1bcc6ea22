"""The tasks' figures: the trajectory (target, achieved, estimated, IK floor) and damage detection/recovery."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from selfmodel.base.atomic import atomic_write  # noqa: E402


def _save(fig, path: Path) -> None:
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)


def trajectory_figure(arrays: dict, path: Path) -> None:
    """Target path, the true path the self-model's joint angles give, its own estimate, the IK floor; and the
    tracking error per waypoint."""
    fig = plt.figure(figsize=(11, 4.2))
    fig.subplots_adjust(wspace=0.35)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for key, style, label in (("floor", "tab:green", "IK floor"), ("targets", "k--", "target"),
                              ("achieved", "tab:red", "achieved (true arm)"),
                              ("predicted", "tab:blue", "self-model estimate")):
        pts = arrays[key].numpy()
        if key == "targets":
            ax.plot(*pts.T, style, label=label, lw=1)
        elif key == "floor":
            ax.plot(*pts.T, "-", color=style, label=label, lw=1)
        else:
            ax.plot(*pts.T, "o-", color=style, label=label, ms=2, lw=1)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(1000 * arrays["error"].numpy(), "o-", ms=3, color="tab:red", label="achieved vs target")
    floor_err = (arrays["floor"] - arrays["targets"]).norm(dim=1)
    ax2.plot(1000 * floor_err.numpy(), "-", color="tab:green", label="IK floor")
    ax2.set_xlabel("waypoint")
    ax2.set_ylabel("tracking error (mm)")
    ax2.legend(fontsize=8)
    _save(fig, path)


def damage_figure(arrays: dict, path: Path) -> None:
    """Left: the error stream across the switch with the threshold; right: test MSE against new frames."""
    det, rec = arrays["detection"], arrays["recovery"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    stream = torch.cat([det["intact_errors"], det["damaged_errors"]]).numpy()
    n_i = len(det["intact_errors"])
    ax.plot(stream, "o", ms=3, color="0.5", label="per-frame error")
    window = len(stream) - len(det["alarms"]) + 1
    means = torch.as_tensor(stream).unfold(0, window, 1).mean(1).numpy()
    ax.plot(range(window - 1, len(stream)), means, "-", color="tab:blue", label=f"mean of {window}")
    ax.axhline(det["threshold"], color="tab:red", ls="--", label="threshold")
    ax.axvline(n_i - 0.5, color="k", lw=1, label="damage")
    ax.set_xlabel("frame")
    ax.set_ylabel("mask MSE vs pipeline mask")
    ax.legend(fontsize=7)
    ns = sorted(rec["mse_after"])
    ax2.plot(ns, [rec["mse_after"][n] for n in ns], "o-", color="tab:red", label="fine-tuned self-model")
    ax2.plot(ns, [rec["nn_mse"][n] for n in ns], "s--", color="tab:gray", label="NN on the same frames")
    ax2.axhline(rec["mse_before"], color="k", ls=":", label="before fine-tuning")
    ax2.set_xscale("log")
    ax2.set_xlabel("new frames")
    ax2.set_ylabel("test mask MSE (damaged)")
    ax2.legend(fontsize=7)
    _save(fig, path)



