"""Lighter render meshes: the robots' visual-only meshes decimated once, cached, swapped into the scene XML.

On a CPU, MuJoCo's offscreen images go through Mesa's llvmpipe, whose cost grows with the triangles drawn,
not the pixels: the GR1's visual meshes hold 502k faces (one torso mesh 174k), the Panda's 168k, and a 64 px
GR1 image took 143 ms, 53 ms with its twelve largest meshes hidden (256 px: 166 vs 70 ms). Data generation
and evaluation spend most of their time there (docs/performance.md). :func:`simplify_meshes_in_xml` replaces
every mesh asset that only visual geoms use (no collisions: contype = conaffinity = 0) and that has more than
:data:`MAX_FACES` faces by a quadric-error decimation of it (fast-simplification) to that many faces or
:data:`KEEP_FRACTION` of them, whichever is more, written as a binary STL under
``$DCVLA_MESH_CACHE_DIR`` (default ``~/.cache/dcvla/render_meshes``), keyed by the source file's bytes and
the settings. Collision meshes, and so the physics, are untouched (tested: the same expert actions and body
masses); the images differ by the detail lost (measured in docs/performance.md).
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from framework.core.atomic import atomic_write_file

MAX_FACES = 4000  # meshes with more faces than this are decimated
KEEP_FRACTION = 0.1  # ... to at most this share of their faces (and never below MAX_FACES)
_VERSION = 2  # bump when the decimation changes (invalidates the cache)


def mesh_cache_dir() -> Path:
    """``$DCVLA_MESH_CACHE_DIR`` if set, else ``~/.cache/dcvla/render_meshes``."""
    env = os.environ.get("DCVLA_MESH_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "dcvla" / "render_meshes"


def read_stl(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a binary or ASCII STL file's bytes.

    Raises:
        ValueError: Neither format (names ``name``).
    """
    if len(data) >= 84:
        count = int(np.frombuffer(data, np.uint32, 1, 80)[0])
        if len(data) == 84 + 50 * count:
            record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
            corners = np.frombuffer(data, record, count, 84)["corners"].reshape(-1, 3)
            return _weld(corners.astype(np.float64))
    text = data.decode("ascii", errors="replace")
    if text.lstrip().startswith("solid") and "vertex" in text:
        values = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
        return _weld(np.array(values, np.float64))
    raise ValueError(f"{name}: not a binary or ASCII STL file")


def read_obj(text: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangulated faces (F, 3) of a Wavefront OBJ's text (``v`` and ``f`` lines)."""
    verts, faces = [], []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            ids = [int(p.split("/")[0]) for p in parts[1:]]
            ids = [i - 1 if i > 0 else len(verts) + i for i in ids]  # 1-based, or relative (negative)
            faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
    return np.array(verts, np.float64).reshape(-1, 3), np.array(faces, np.int64).reshape(-1, 3)


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices of an STL's triangle soup (C*3, 3): unique rows and faces indexing them."""
    verts, inverse = np.unique(corners, axis=0, return_inverse=True)
    return verts, inverse.reshape(-1, 3).astype(np.int64)


def write_stl(verts: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary STL of the mesh (normals left zero: MuJoCo computes its own)."""
    record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
    out = np.zeros(len(faces), record)
    out["corners"] = verts[faces].astype(np.float32)
    return b"dcvla decimated render mesh".ljust(80, b" ") + np.uint32(len(faces)).tobytes() + out.tobytes()


def decimate(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh decimated to ``max(MAX_FACES, KEEP_FRACTION * faces)`` faces (unchanged when below)."""
    import fast_simplification

    target = max(MAX_FACES, int(KEEP_FRACTION * len(faces)))
    if len(faces) <= target:
        return verts, faces
    new_verts, new_faces = fast_simplification.simplify(
        verts.astype(np.float32), faces.astype(np.int32), target_count=target
    )
    return np.asarray(new_verts, np.float64), np.asarray(new_faces, np.int64)


def simplified_mesh_file(source: Path) -> Path | None:
    """The cached decimated copy of ``source`` (made on first use); None when it needs no decimation."""
    data = source.read_bytes()
    key = hashlib.sha1(data + f"|{MAX_FACES}|{KEEP_FRACTION}|{_VERSION}".encode()).hexdigest()[:16]
    target = mesh_cache_dir() / f"{source.stem}-{key}.stl"
    if target.is_file():
        return target
    if source.suffix.lower() == ".obj":
        verts, faces = read_obj(data.decode("utf-8", errors="replace"))
        verts, faces = _weld(verts[faces].reshape(-1, 3))  # one vertex per position (OBJs split at uv seams)
    else:
        verts, faces = read_stl(data, str(source))
    if len(faces) <= MAX_FACES:
        return None
    verts, faces = decimate(verts, faces)
    target.parent.mkdir(parents=True, exist_ok=True)
    payload = write_stl(verts, faces)
    atomic_write_file(target, lambda tmp: tmp.write_bytes(payload))
    return target


def _collides(geom: ET.Element, defaults: dict[str, dict[str, str]]) -> bool:
    """Whether a geom can collide (contype or conaffinity not 0, its class defaults included)."""
    inherited = defaults.get(geom.get("class", "main"), {})
    contype = geom.get("contype", inherited.get("contype", "1"))
    conaffinity = geom.get("conaffinity", inherited.get("conaffinity", "1"))
    return not (contype == "0" and conaffinity == "0")


def _geom_defaults(root: ET.Element) -> dict[str, dict[str, str]]:
    """``{class: {attribute: value}}`` of every ``<default>`` class's geom settings (nesting flattened)."""
    out: dict[str, dict[str, str]] = {}

    def walk(node: ET.Element, inherited: dict[str, str]) -> None:
        for child in node.findall("default"):
            own = dict(inherited)
            geom = child.find("geom")
            if geom is not None:
                own.update(geom.attrib)
            out[child.get("class", "main")] = own
            walk(child, own)

    walk(root, {})
    return out


def simplify_meshes_in_xml(xml: str) -> str:
    """The MJCF ``xml`` with every large visual-only mesh asset pointing at its decimated copy.

    A mesh asset is replaced only if every geom that uses it cannot collide; a mesh scaled or otherwise
    transformed by the asset keeps those attributes (they apply to the new file alike).
    """
    root = ET.fromstring(xml)
    asset = root.find("asset")
    if asset is None:
        return xml
    defaults = _geom_defaults(root)
    colliding = {g.get("mesh") for g in root.iter("geom") if g.get("mesh") and _collides(g, defaults)}
    changed = False
    for mesh in asset.findall("mesh"):
        file, name = mesh.get("file"), mesh.get("name")
        if not file or name in colliding or not Path(file).is_file():
            continue
        replacement = simplified_mesh_file(Path(file))
        if replacement is not None:
            mesh.set("file", str(replacement))
            changed = True
    return ET.tostring(root, encoding="unicode") if changed else xml
