"""Issue 14, reproduction 2: a damaged or foreign render cache is rendered again (once, with a warning), never
used and never a traceback; a killed write's temporary file is cleaned."""

import io
import os
import time
import zipfile

import numpy as np
import pytest

from selfmodel.data.cache import RenderSet, cache_key, clean_stale_tmp, load_or_build


def _renders(n: int, res: int = 8, seed: int = 0) -> RenderSet:
    rng = np.random.default_rng(seed)
    return RenderSet(
        q=rng.normal(size=(n, 4)).astype(np.float32),
        rgb=rng.integers(0, 256, size=(n, res, res, 3), dtype=np.uint8),
        robot_mask=rng.random((n, res, res)) > 0.5,
        geometry_mask=rng.random((n, res, res)) > 0.3,
        ee=rng.normal(size=(n, 3)).astype(np.float32),
    )


def _spec(split: str = "val", count: int = 5) -> dict:
    return {"variant": "intact", "resolution": 8, "seed": 0, "split": split, "count": count}


class Builder:
    def __init__(self, renders: RenderSet) -> None:
        self.renders, self.calls = renders, 0

    def __call__(self) -> RenderSet:
        self.calls += 1
        return self.renders


def _same(a: RenderSet, b: RenderSet) -> bool:
    return a.digest() == b.digest()


def _cached(tmp_path, spec):
    build = Builder(_renders(spec["count"]))
    load_or_build(tmp_path, spec, build)
    return tmp_path / f"renders-{cache_key(spec)}.npz", build.renders


@pytest.mark.parametrize("damage", ["truncate", "flip_bytes", "empty", "not_a_zip", "drop_member"])
def test_a_damaged_cache_is_rendered_again_once_with_a_warning(tmp_path, capsys, damage):
    spec = _spec()
    path, good = _cached(tmp_path, spec)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip_bytes":  # inside the image array's bytes: the zip's CRC or the digest notices
        b = bytearray(data)
        for k in range(len(b) // 2, len(b) // 2 + 64):
            b[k] ^= 0xFF
        path.write_bytes(bytes(b))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "not_a_zip":
        path.write_text("hello")
    else:  # a valid zip without the images
        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist() if not n.startswith("rgb")}
        with zipfile.ZipFile(path, "w") as z:
            for n, blob in members.items():
                z.writestr(n, blob)
    build = Builder(good)
    renders, built = load_or_build(tmp_path, spec, build)
    assert built and build.calls == 1 and _same(renders, good)
    err = capsys.readouterr().err
    assert "warning: render cache" in err and "rendering it again" in err and len(err.strip().splitlines()) == 1
    again, built = load_or_build(tmp_path, spec, Builder(good))  # the rebuilt file is good
    assert not built and _same(again, good)


def test_a_valid_cache_of_another_split_copied_over_a_key_is_refused(tmp_path, capsys):
    val, test = _spec("val"), _spec("test")  # same count and resolution: only the stored key tells them apart
    val_path, _ = _cached(tmp_path, val)
    test_path, _ = _cached(tmp_path, test)
    test_renders = _renders(5, seed=7)
    test_path.write_bytes(val_path.read_bytes())
    renders, built = load_or_build(tmp_path, test, Builder(test_renders))
    assert built and _same(renders, test_renders)
    assert "written for another spec" in capsys.readouterr().err


def test_a_file_with_another_pose_count_or_resolution_is_refused(tmp_path, capsys):
    spec = _spec(count=5)
    path = tmp_path / f"renders-{cache_key(spec)}.npz"
    path.write_bytes(_renders(4).to_bytes(cache_key(spec)))  # right key, wrong count
    renders, built = load_or_build(tmp_path, spec, Builder(_renders(5)))
    assert built and len(renders) == 5
    assert "holds 4 poses, the spec asks for 5" in capsys.readouterr().err
    path.write_bytes(_renders(5, res=16).to_bytes(cache_key(spec)))
    load_or_build(tmp_path, spec, Builder(_renders(5)))
    assert "the spec asks for 8x8" in capsys.readouterr().err


def test_content_that_does_not_match_its_digest_is_refused(tmp_path, capsys):
    spec = _spec()
    path = tmp_path / f"renders-{cache_key(spec)}.npz"
    r = _renders(5)
    blob = r.to_bytes(cache_key(spec))
    r.rgb[0, 0, 0, 0] ^= 1  # a file rewritten with other pixels but the old digest
    other = r.to_bytes(cache_key(spec))
    # splice: other's arrays with blob's digest member
    with (zipfile.ZipFile(path, "w") as z, zipfile.ZipFile(io.BytesIO(other)) as zo,
          zipfile.ZipFile(io.BytesIO(blob)) as zb):
        for n in zo.namelist():
            z.writestr(n, (zb if n.startswith("digest") else zo).read(n))
    load_or_build(tmp_path, spec, Builder(_renders(5)))
    assert "does not match the digest" in capsys.readouterr().err


def test_an_older_cache_without_key_and_digest_is_kept_and_upgraded(tmp_path):
    spec = _spec()
    path = tmp_path / f"renders-{cache_key(spec)}.npz"
    r = _renders(5)
    buf = io.BytesIO()
    np.savez(buf, q=r.q, rgb=r.rgb, robot_mask=np.packbits(r.robot_mask, axis=-1),
             geometry_mask=np.packbits(r.geometry_mask, axis=-1), ee=r.ee, width=np.array(8))
    path.write_bytes(buf.getvalue())
    build = Builder(_renders(5, seed=9))
    renders, built = load_or_build(tmp_path, spec, build)
    assert not built and build.calls == 0 and _same(renders, r)
    with np.load(path) as z:
        assert str(z["spec_key"]) == cache_key(spec) and str(z["digest"]) == r.digest()


def test_stale_temporary_files_of_a_killed_write_are_removed_fresh_ones_kept(tmp_path):
    spec = _spec()
    stale = tmp_path / f".renders-{cache_key(spec)}.npz.abc123.tmp"
    fresh = tmp_path / f".renders-{cache_key(spec)}.npz.def456.tmp"
    stale.write_bytes(b"half a file")
    fresh.write_bytes(b"being written")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    load_or_build(tmp_path, spec, Builder(_renders(5)))
    assert not stale.exists() and fresh.exists()
    assert clean_stale_tmp(tmp_path, max_age_s=-1) == [fresh]


def test_the_datamodule_renders_a_damaged_split_again_and_gets_the_same_frames(tmp_path, capsys):
    from selfmodel.data.sim import SimDataModule

    kw = dict(resolution=16, n_train=6, n_val=3, n_test=3, seed=5, cache_dir=str(tmp_path), progress=False)
    first = SimDataModule(**kw)
    first.setup()
    for f in tmp_path.glob("renders-*.npz"):
        f.write_bytes(f.read_bytes()[:100])  # every split damaged
    again = SimDataModule(**kw)
    again.setup()
    assert sorted(again.rendered_splits) == ["test", "train", "val"]
    for split in ("train", "val", "test"):
        assert again.renders[split].digest() == first.renders[split].digest()
    assert capsys.readouterr().err.count("rendering it again") == 3
