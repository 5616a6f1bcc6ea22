"""STL meshes, binary and ASCII: read, check, and hand MuJoCo a binary file it can load.

Why its own module: MuJoCo 4 reads only binary STL ("perhaps this is an ASCII file?"), yet CAD exporters and
many ROS packages ship ASCII STL. A robot file's ASCII STL is parsed here (numpy, float32 like a binary STL)
and written once as a binary STL into a cache folder named by the ASCII file's content hash, so the robot file
and its folder stay untouched and the same mesh always gives the same bytes (and the same renders). A file
that is neither a complete binary STL nor a parsable ASCII STL fails with one line naming it.

The cache folder is ``$SELFMODEL_MESH_CACHE``, else ``$XDG_CACHE_HOME/selfmodel/meshes``, else
``~/.cache/selfmodel/meshes``; writes are atomic (a temporary file renamed into place).

Example:
    >>> tris = read_stl("link.stl")             # (T, 3, 3) float32 metres (the file's units)  # doctest: +SKIP
    >>> path = loadable_stl(Path("link.stl"))   # the file itself if binary, else its binary copy  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import os
import re
import struct
from pathlib import Path

import numpy as np

from selfmodel.base.atomic import atomic_write_bytes

HEADER_BYTES = 80
RECORD_DTYPE = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
MAX_TRIANGLES = 200_000  # MuJoCo's limit for one STL mesh
_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
# ASCII STLs already converted in this process: (path, size, mtime_ns, cache folder) -> binary copy
_CONVERTED: dict[tuple[str, int, int, str], Path] = {}
_VERTEX = re.compile(rf"^\s*vertex\s+({_FLOAT})\s+({_FLOAT})\s+({_FLOAT})\s*$")


def _binary_count(data: bytes) -> int | None:
    """The triangle count of ``data`` when it is a complete binary STL (84 + 50 T bytes), else None."""
    if len(data) < HEADER_BYTES + 4:
        return None
    (count,) = struct.unpack_from("<I", data, HEADER_BYTES)
    return count if len(data) == HEADER_BYTES + 4 + 50 * count else None


def _parse_ascii(data: bytes, name: str) -> np.ndarray:
    """(T, 3, 3) float32 triangles of an ASCII STL; ValueError naming ``name`` and the line at fault."""
    if not data.lstrip().lower().startswith(b"solid"):
        if len(data) >= HEADER_BYTES + 4:
            (count,) = struct.unpack_from("<I", data, HEADER_BYTES)
            size = f"its binary header says {count} triangles ({HEADER_BYTES + 4 + 50 * count} bytes)"
        else:
            size = f"a binary STL has at least {HEADER_BYTES + 4} bytes"
        raise ValueError(f"STL mesh {name} is not a valid STL: neither a complete binary STL ({size}, the file has "
                         f"{len(data)} bytes) nor an ASCII STL (which starts with 'solid')")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(f"STL mesh {name} is not a valid STL: it starts with 'solid' but is not ASCII text, nor "
                         f"a complete binary STL ({len(data)} bytes)") from None
    lines = text.splitlines()
    verts: list[tuple[float, float, float]] = []
    in_loop, ended = 0, False
    for lineno, line in enumerate(lines, start=1):
        word = line.split(maxsplit=1)[0].lower() if line.strip() else ""
        if word in ("", "solid", "facet", "endfacet"):
            continue
        if word == "outer":
            in_loop = 0
        elif word == "vertex":
            match = _VERTEX.match(line)
            if match is None:
                raise ValueError(f"STL mesh {name} line {lineno}: a vertex needs 3 numbers, got {line.strip()!r}")
            verts.append((float(match[1]), float(match[2]), float(match[3])))
            in_loop += 1
        elif word == "endloop":
            if in_loop != 3:
                raise ValueError(f"STL mesh {name} line {lineno}: a facet has {in_loop} vertices, STL needs 3")
        elif word == "endsolid":
            ended = True
            break
        else:
            raise ValueError(f"STL mesh {name} line {lineno}: unexpected {line.strip()[:40]!r} in an ASCII STL")
    if not ended:
        raise ValueError(f"STL mesh {name} is truncated: no 'endsolid' line")
    if not verts or len(verts) % 3:
        raise ValueError(f"STL mesh {name} has {len(verts)} vertices; need 3 per facet and at least one facet")
    tris = np.asarray(verts, dtype=np.float32).reshape(-1, 3, 3)
    if not np.isfinite(tris).all():
        raise ValueError(f"STL mesh {name} has non-finite vertex coordinates")
    return tris


def read_stl(path: str | os.PathLike) -> np.ndarray:
    """(T, 3, 3) float32 triangles of a binary or ASCII STL, in the file's units.

    Raises:
        FileNotFoundError: no such file. ValueError: not a valid STL (one line naming the file).
    """
    path = Path(path)
    data = path.read_bytes()
    count = _binary_count(data)
    if count is not None:
        if count == 0:
            raise ValueError(f"STL mesh {path} holds no triangles")
        tris = np.frombuffer(data, RECORD_DTYPE, count=count, offset=HEADER_BYTES + 4)["vertices"].copy()
        if not np.isfinite(tris).all():
            raise ValueError(f"STL mesh {path} has non-finite vertex coordinates")
        return tris
    return _parse_ascii(data, str(path))


def binary_stl_bytes(triangles: np.ndarray) -> bytes:
    """A binary STL of ``triangles`` (T, 3, 3) with right-hand facet normals, zero header and attributes."""
    tris = np.asarray(triangles, dtype=np.float32).reshape(-1, 3, 3)
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]).astype(np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    records = np.zeros(len(tris), RECORD_DTYPE)
    records["normal"], records["vertices"] = normals, tris
    return b"\0" * HEADER_BYTES + struct.pack("<I", len(tris)) + records.tobytes()


#: a box's six faces as corner indices (corner k takes x, y, z from bits 2, 1, 0 of k), counter-clockwise seen
#: from outside
BOX_FACES = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))


def write_box_stl(path: str | os.PathLike, lo, hi) -> Path:
    """Write the axis-aligned box with corners ``lo`` < ``hi`` (3 numbers each, in the file's own unit) as a
    binary STL of 12 outward-facing triangles, atomically; returns the path. The meshes of the small robot
    files that tests and benchmarks write.

    Example:
        >>> import tempfile
        >>> path = write_box_stl(Path(tempfile.mkdtemp()) / "link.stl", (-10, -10, 0), (10, 10, 80))
        >>> read_stl(path).shape, path.stat().st_size
        ((12, 3, 3), 684)
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != (3,) or hi.shape != (3,) or not (hi > lo).all():
        raise ValueError(f"a box needs corners lo < hi (3 numbers each), got {lo.tolist()} and {hi.tolist()}")
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    faces = [(a, b, c) for a, b, c, _ in BOX_FACES] + [(a, c, d) for a, _, c, d in BOX_FACES]
    path = Path(path)
    atomic_write_bytes(path, binary_stl_bytes(corners[np.array(faces)]))
    return path


def mesh_cache_dir() -> Path:
    """Where binary copies of ASCII STLs are kept (see the module docstring)."""
    if explicit := os.environ.get("SELFMODEL_MESH_CACHE"):
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "selfmodel" / "meshes"


def loadable_stl(path: Path) -> Path:
    """``path`` when it is a binary STL MuJoCo can load; for an ASCII STL, its binary copy in the cache.

    Raises:
        ValueError: not a valid STL, or more triangles than MuJoCo takes (one line naming the file).
    """
    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns, str(mesh_cache_dir()))
    if key in _CONVERTED and _CONVERTED[key].is_file():
        return _CONVERTED[key]
    data = path.read_bytes()
    count = _binary_count(data)
    if count is not None:
        tris_count = count
    else:
        tris = _parse_ascii(data, str(path))
        tris_count = len(tris)
    if tris_count == 0:
        raise ValueError(f"STL mesh {path} holds no triangles")
    if tris_count > MAX_TRIANGLES:
        raise ValueError(f"STL mesh {path} has {tris_count} triangles; MuJoCo takes at most {MAX_TRIANGLES} "
                         "per mesh (decimate it)")
    if count is not None:
        return path
    out = mesh_cache_dir() / f"{hashlib.sha256(data).hexdigest()[:24]}.stl"
    binary = binary_stl_bytes(tris)
    if not out.is_file() or out.read_bytes() != binary:
        atomic_write_bytes(out, binary)
    _CONVERTED[key] = out
    return out
