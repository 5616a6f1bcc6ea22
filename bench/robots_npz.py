"""The self-model on FFKSM-format data: make npz sets of FFKSM-like arms drawn white on black with the base
in the mask, train ``python train.py data=npz data.path=FILE`` with the defaults on each, print a table.

    python bench/robots_npz.py make OUT_DIR [--frames 10000]      # writes OUT_DIR/{arm,urdf_arm}.npz
    python bench/robots_npz.py train OUT_DIR [extra overrides]    # trains on each, prints the table

Sets (the project's renderer, robot and base = 1 on 0, angles in degrees, FFKSM's camera):
- ``arm``: the project's 4-DOF arm with its base in the mask (``data.mask_base=true``).
- ``urdf_arm``: another 4-DOF arm from a URDF with STL meshes behind ``package://`` URIs: other link lengths,
  a pedestal base, its yaw about -z and its pitches about -y (another sign convention), mounted 0.25 m up.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from selfmodel.data.export_npz import export_arrays  # noqa: E402
from selfmodel.data.npz import write_npz  # noqa: E402
from selfmodel.data.sim import SimDataModule  # noqa: E402
from sim.stl import write_box_stl  # noqa: E402


def write_urdf_arm(folder: Path) -> Path:
    """An FFKSM-like printed arm as a ROS package (meshes in mm): pedestal, turret, links 0.08 / 0.12 / 0.07 m."""
    pkg = folder / "ffksm_like"
    mm = 1000.0
    write_box_stl(pkg / "meshes" / "pedestal.stl", (-40, -40, 0), (40, 40, 220))
    write_box_stl(pkg / "meshes" / "turret.stl", (-20, -24, -20), (20, 24, 20))
    write_box_stl(pkg / "meshes" / "l1.stl", (-14, -18, 0), (14, 18, 0.08 * mm))
    write_box_stl(pkg / "meshes" / "l2.stl", (-13, -17, 0), (13, 17, 0.12 * mm))
    write_box_stl(pkg / "meshes" / "l3.stl", (-12, -22, 0), (12, 22, 0.07 * mm))
    inertial = ('<inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" '
                'iyz="0"/></inertial>')

    def link(name, mesh):
        geo = f'<geometry><mesh filename="package://ffksm_like/meshes/{mesh}" scale="0.001 0.001 0.001"/></geometry>'
        return f'<link name="{name}">{inertial}<visual>{geo}</visual><collision>{geo}</collision></link>'

    lim = '<limit lower="-1.5707963" upper="1.5707963" effort="1" velocity="1"/>'
    urdf = pkg / "urdf" / "ffksm_like.urdf"
    urdf.parent.mkdir(parents=True, exist_ok=True)
    urdf.write_text(f"""<robot name="ffksm_like">
  {link("pedestal", "pedestal.stl")}{link("turret", "turret.stl")}{link("l1", "l1.stl")}
  {link("l2", "l2.stl")}{link("l3", "l3.stl")}
  <joint name="yaw" type="revolute"><parent link="pedestal"/><child link="turret"/><origin xyz="0 0 0.25"/>
    <axis xyz="0 0 -1"/>{lim}</joint>
  <joint name="shoulder" type="revolute"><parent link="turret"/><child link="l1"/><axis xyz="0 -1 0"/>{lim}</joint>
  <joint name="elbow" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.08"/>
    <axis xyz="0 -1 0"/>{lim}</joint>
  <joint name="wrist" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.12"/>
    <axis xyz="0 -1 0"/>{lim}</joint>
</robot>""")
    return urdf


def make(out: Path, frames: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    n_test = frames // 5
    counts = {"n_train": frames - n_test - 200, "n_val": 200, "n_test": n_test}
    sets = {
        "arm": {"mask_base": True},
        "urdf_arm": {"robot": str(write_urdf_arm(out / "robots")), "mask_base": True},
    }
    for name, opts in sets.items():
        dm = SimDataModule(cache_dir=str(out / "cache"), progress=True, **counts, **opts)
        data = export_arrays(dm)
        write_npz(out / f"{name}.npz", data)
        print(f"{name}: {len(data.images)} frames, robot on {data.images.mean():.2%} of pixels -> {out / name}.npz")


def train(out: Path, extra: list[str]) -> None:
    rows = []
    for path in sorted(out.glob("*.npz")):
        run = out / "runs" / path.stem
        cmd = [sys.executable, str(ROOT / "train.py"), "data=npz", f"data.path={path}", f"hydra.run.dir={run}",
               "trainer.enable_progress_bar=false", *extra]
        subprocess.run(cmd, cwd=ROOT, check=True)
        m = json.loads((run / "metrics.json").read_text())
        rows.append((path.stem, m["train/steps"], m["test/mask_mse"], m["test/nn_mask_mse"], m["test/random_mask_mse"],
                     m["test/mask_mse_ratio_nn"], m["test/iou"]))
    print("| set | steps | mask MSE | NN | random | MSE / NN | IoU |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.0f} | {r[2]:.4f} | {r[3]:.4f} | {r[4]:.4f} | {r[5]:.2f} | {r[6]:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("make", "train"):
        raise SystemExit(__doc__)
    folder = Path(sys.argv[2])
    if sys.argv[1] == "make":
        n = int(sys.argv[sys.argv.index("--frames") + 1]) if "--frames" in sys.argv else 10_000
        make(folder, n)
    else:
        train(folder, sys.argv[3:])
