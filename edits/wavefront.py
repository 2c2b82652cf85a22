"""Wavefront OBJ colours and textures, aligned with the file's own vertices.

``hl.mesh.read_obj`` keeps every ``v`` line as one vertex, in file order,
and ignores texture coordinates; trimesh reads textures but splits vertices
at UV seams (one vertex per distinct ``v/vt`` pair), so its vertices no
longer line up with the file. Here the two are kept apart, as OBJ itself
does: positions stay per ``v`` line, and every face *corner* names its
``vt``, so a vertex on a seam keeps one index and has several UVs
(:class:`~edits.styled.Look` ``uv`` + ``uv_faces``).

What is read, in this order of precedence:

1. a texture: ``map_Kd`` of the materials the faces use (one image per mesh),
   with the faces' ``vt`` coordinates;
2. vertex colours written as ``v x y z r g b`` (MeshLab, Text2Mesh);
3. the diffuse colour ``Kd`` of each face's material, as face colours.

A texture is taken as is: its material's ``Kd`` (often a gray the exporter
left there) is not multiplied in, as Blender and MeshLab show it.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from hl.errors import InputError

log = logging.getLogger("edits")

def read_obj_look(path: str | os.PathLike, F: np.ndarray, n_vertices: int):
    """The colours or texture of an OBJ file, on the faces ``hl.mesh.read_obj`` gave.

    Parameters
    ----------
    path : path of the OBJ
    F : (m, 3) int64
        The file's triangles as ``hl.mesh.load_mesh`` read them (polygons
        split into fans), to line the corners up with.
    n_vertices : int

    Returns
    -------
    Look

    Raises
    ------
    InputError
        A material library or texture that is missing or unreadable, more
        than one texture, faces of a textured material without ``vt``.
    """
    from .look import Look, gray

    path = Path(path)
    text = path.read_bytes().decode("utf-8", errors="replace").replace("\\\r\n", " ").replace("\\\n", " ")
    lines = text.splitlines()
    faces = _read_faces(lines, path)
    if faces is not None and len(faces[0]) != len(F):
        raise RuntimeError(f"{path}: read {len(faces[0])} triangles, hl.mesh read {len(F)}")
    if faces is not None and not np.array_equal(faces[0], F):
        raise RuntimeError(f"{path}: corner order differs from hl.mesh.read_obj's")
    colors = _vertex_colors(lines, n_vertices)
    materials = _read_materials(path, lines)
    if faces is None:
        return Look(vertex_colors=colors)
    _, vt_of_corner, material_of_face, material_names = faces
    used = sorted({material_names[k] for k in np.unique(material_of_face) if k >= 0})
    textured = {name: materials[name]["map_Kd"] for name in used
                if name in materials and materials[name].get("map_Kd") is not None}
    images = sorted({str(p) for p in textured.values()})
    if len(images) > 1:
        raise InputError(f"{path}: its materials use {len(images)} textures ({', '.join(Path(i).name for i in images)}); "
                         "hl-edit reads meshes with one texture atlas (bake them into one first)")
    uv = _texture_coordinates(lines, path)
    if images:
        missing = np.flatnonzero((vt_of_corner < 0).any(axis=1))
        if len(missing) or len(uv) == 0:
            raise InputError(f"{path}: {len(missing) or len(F)} of {len(F)} faces lack texture coordinates (vt), "
                             f"but their material has the texture {Path(images[0]).name}")
        if vt_of_corner.max() >= len(uv):
            raise InputError(f"{path}: faces use texture coordinate {int(vt_of_corner.max()) + 1}, "
                             f"which does not exist ({len(uv)} vt lines)")
        name = next(iter(textured))
        return Look(texture=read_image(textured[name], f"map_Kd of material '{name}'"),
                    uv=uv, uv_faces=vt_of_corner, vertex_colors=colors)
    has_uv = len(uv) and np.all(vt_of_corner >= 0) and vt_of_corner.max() < len(uv)
    uv_kwargs = dict(uv=uv, uv_faces=vt_of_corner) if has_uv else {}
    if colors is not None:
        return Look(vertex_colors=colors, **uv_kwargs)
    kd = {name: materials[name]["Kd"] for name in used if name in materials and "Kd" in materials[name]}
    if kd:
        gray_kd = tuple(gray())
        table = np.array([kd.get(name, gray_kd) for name in material_names] + [gray_kd], dtype=np.float64)
        per_face = table[material_of_face]  # material -1 (none) picks the last row
        return Look(corner_colors=np.repeat(per_face[:, None, :], 3, axis=1), **uv_kwargs)
    return Look(**uv_kwargs)


def _vertex_colors(lines: list[str], n_vertices: int) -> np.ndarray | None:
    """(n, 3) float64 from ``v x y z r g b`` lines, or None when not every vertex has a colour."""
    rows = [ln.split("#", 1)[0].split() for ln in lines if ln.startswith(("v ", "v\t"))]
    if len(rows) != n_vertices or not rows or any(len(r) != 7 for r in rows):
        return None
    try:
        colors = np.array([r[4:7] for r in rows], dtype=np.float64)
    except ValueError:
        return None
    if not np.all(np.isfinite(colors)) or colors.min() < 0:
        return None
    return np.clip(colors / 255.0 if colors.max() > 1.0 else colors, 0.0, 1.0)


def _texture_coordinates(lines: list[str], path: Path) -> np.ndarray:
    """(t, 2) float64: u, v of every ``vt`` line (a third coordinate is ignored)."""
    rows = [ln.split("#", 1)[0].split()[1:3] for ln in lines if ln.startswith(("vt ", "vt\t"))]
    try:
        uv = np.array(rows, dtype=np.float64).reshape(-1, 2)
    except ValueError:
        raise InputError(f"{path}: a 'vt' line does not hold two numbers (truncated or corrupt file?)") from None
    if not np.all(np.isfinite(uv)):
        raise InputError(f"{path}: texture coordinates contain NaN or infinite values")
    return uv


def _read_faces(lines: list[str], path: Path):
    """Per triangle (fans, as hl.mesh.read_obj): vertex indices, vt indices (-1: none), material.

    Returns None for a file without faces; otherwise ``(F, vt_of_corner,
    material_of_face, material_names)`` with material -1 for faces before
    any ``usemtl``.
    """
    fast = _read_faces_fast(lines)
    if fast is not None:
        return fast
    tris, vts, mats = [], [], []
    names: list[str] = []
    index_of: dict[str, int] = {}
    n_v = n_vt = 0
    current = -1
    for line in lines:
        if line.startswith(("v ", "v\t")):
            n_v += 1
        elif line.startswith(("vt ", "vt\t")):
            n_vt += 1
        elif line.startswith(("usemtl ", "usemtl\t")):
            name = line.split("#", 1)[0].split(None, 1)[1].strip() if len(line.split()) > 1 else ""
            current = index_of.setdefault(name, len(names))
            if current == len(names):
                names.append(name)
        elif line.startswith(("f ", "f\t")):
            corners = line.split("#", 1)[0].split()[1:]
            v_idx, t_idx = [], []
            for token in corners:
                parts = token.split("/")
                v_idx.append(_index(parts[0], n_v))
                t_idx.append(_index(parts[1], n_vt) if len(parts) > 1 and parts[1] else -1)
            for k in range(1, len(corners) - 1):
                tris.append((v_idx[0], v_idx[k], v_idx[k + 1]))
                vts.append((t_idx[0], t_idx[k], t_idx[k + 1]))
                mats.append(current)
    if not tris:
        return None
    return (np.asarray(tris, np.int64), np.asarray(vts, np.int64), np.asarray(mats, np.int64), names)


def _read_faces_fast(lines: list[str]):
    """Vectorised :func:`_read_faces` for the common case: triangles ``a/b`` or ``a/b/c`` with positive
    indices and at most one ``usemtl`` before them; None otherwise (the line reader handles it)."""
    import warnings

    first = next((k for k, ln in enumerate(lines) if ln.startswith("f ")), None)
    if first is None or any(ln.startswith("f\t") for ln in lines):
        return None
    f_lines = [ln for ln in lines if ln.startswith("f ")]
    materials = [(k, ln) for k, ln in enumerate(lines) if ln.startswith("usemtl")]
    corner = f_lines[0].split()[1] if len(f_lines[0].split()) > 1 else ""
    parts = corner.count("/") + 1
    if len(materials) > 1 or (materials and materials[0][0] > first) or parts not in (2, 3) or "//" in corner:
        return None
    text = " ".join(ln[2:] for ln in f_lines)
    if any(ln.count(" ") != 3 or ln.count("/") != 3 * (parts - 1) for ln in f_lines) or "-" in text or "#" in text:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            values = np.fromstring(text.replace("/", " "), dtype=np.int64, sep=" ")
        except ValueError:
            return None
    if values.size != 3 * parts * len(f_lines):
        return None
    values = values.reshape(-1, 3, parts) - 1
    names = [materials[0][1].split("#", 1)[0].split(None, 1)[1].strip()] if materials and \
        len(materials[0][1].split()) > 1 else []
    material = np.full(len(values), 0 if names else -1, dtype=np.int64)
    return values[:, :, 0].copy(), values[:, :, 1].copy(), material, names


def _index(token: str, count: int) -> int:
    """0-based index of an OBJ reference (1-based, or negative = relative to the ones defined so far)."""
    try:
        value = int(token)
    except ValueError:
        return -1
    return value - 1 if value > 0 else count + value


def _read_materials(obj_path: Path, lines: list[str]) -> dict[str, dict]:
    """Every material of the ``mtllib`` files an OBJ names: ``{name: {"Kd": rgb, "map_Kd": Path}}``."""
    materials: dict[str, dict] = {}
    for line in lines:
        if not line.startswith("mtllib"):
            continue
        rest = line.split("#", 1)[0][len("mtllib"):].strip()
        if not rest:
            continue
        mtl = next(filter(None, (_resolve(obj_path.parent, name) for name in [rest, *rest.split()])), None)
        if mtl is None:
            raise InputError(f"{obj_path}: material library {rest}: no such file")
        try:
            text = mtl.read_bytes().decode("utf-8", errors="replace")
        except OSError as exc:
            raise InputError(f"{mtl}: cannot read material library ({exc.strerror or type(exc).__name__})") from None
        materials.update(_parse_mtl(text, mtl))
    return materials


def _parse_mtl(text: str, mtl: Path) -> dict[str, dict]:
    materials: dict[str, dict] = {}
    current = None
    for number, line in enumerate(text.splitlines(), 1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        key = parts[0]
        if key == "newmtl":
            current = materials.setdefault(" ".join(parts[1:]), {})
        elif current is None:
            continue
        elif key == "Kd" and len(parts) >= 4:
            try:
                current["Kd"] = tuple(float(x) for x in parts[1:4])
            except ValueError:
                raise InputError(f"{mtl}: line {number}: Kd needs three numbers") from None
        elif key == "map_Kd" and len(parts) >= 2:
            rest = line.split("#", 1)[0].strip()[len("map_Kd"):].strip()
            image = _resolve(mtl.parent, rest) or _resolve(mtl.parent, parts[-1])
            if image is None:
                raise InputError(f"{mtl}: line {number}: texture {parts[-1]}: no such file")
            current["map_Kd"] = image
    return materials


def _resolve(folder: Path, name: str) -> Path | None:
    """An existing file ``name`` (relative to ``folder``; Windows separators allowed), or None."""
    name = name.strip().strip('"')
    for candidate in (name, name.replace("\\", "/")):
        path = Path(candidate) if Path(candidate).is_absolute() else folder / candidate
        if path.is_file():
            return path
    return None


#: Textures larger than this (texels per side) are refused: they would not fit in memory with the blend.
MAX_TEXTURE = 16384


def read_image(path: Path, what: str) -> np.ndarray:
    """A texture as (H, W, 3) uint8 RGB; alpha is dropped."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            if max(image.size) > MAX_TEXTURE:
                raise InputError(f"{path}: texture is {image.size[0]}×{image.size[1]} "
                                 f"(limit {MAX_TEXTURE} per side)")
            return np.asarray(image.convert("RGB"), dtype=np.uint8).copy()
    except InputError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: cannot read the texture image ({what}): {reason}") from None


def write_obj(path: str | os.PathLike, V: np.ndarray, F: np.ndarray, look) -> list[Path]:
    """Write an OBJ that keeps ``V``'s order exactly (float64 digits), with the look.

    A texture goes to ``OUT.mtl`` + ``OUT.png`` beside it (``usemtl`` /
    ``map_Kd``, faces ``v/vt``); vertex colours to ``v x y z r g b``.
    Corner colours must have been split into vertex colours first
    (:func:`edits.texture.split_vertices`). Every file is written
    atomically, the OBJ last, so it never names a file that is not there.

    Returns
    -------
    list of Path
        OBJ first, then the MTL and PNG when there is a texture.
    """
    from hl.atomic import atomic_path, write_text_atomic
    from hl.render import save_png

    path = Path(path)
    if look.corner_colors is not None and look.texture is None:
        raise ValueError("split corner colours into vertex colours before writing an OBJ")
    header = ["# written by hl-edit: one 'v' per input vertex, in input order"]
    written = []
    if look.texture is not None:
        mtl, png = companion_paths(path)
        save_png(png, look.texture)
        write_text_atomic(mtl, f"# written by hl-edit\nnewmtl style\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\n"
                               f"illum 1\nmap_Kd {png.name}\n")
        header += [f"mtllib {mtl.name}"]
        written = [mtl, png]
    V = np.asarray(V, np.float64)
    if look.texture is None and look.vertex_colors is not None:
        rgb = np.round(np.clip(look.vertex_colors, 0, 1) * 255) / 255
        # every digit: MeshLab truncates c * 255, so 0.705882 would read back as 179, not 180
        v_block = _rows("v", np.hstack([V, rgb]), "%.17g %.17g %.17g %.17g %.17g %.17g")
    else:
        v_block = _rows("v", V, "%.17g %.17g %.17g")
    blocks = header + [v_block]
    if look.texture is not None:
        blocks += [_rows("vt", look.uv, "%.17g %.17g"), "usemtl style"]
        corners = np.stack([np.asarray(F) + 1, np.asarray(look.uv_faces) + 1], axis=2).reshape(-1, 6)
        blocks.append(_rows("f", corners, "%d/%d %d/%d %d/%d"))
    else:
        blocks.append(_rows("f", np.asarray(F) + 1, "%d %d %d"))
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(b for b in blocks if b) + "\n")
    return [path, *written]


def companion_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(OUT.mtl, OUT.png)``: the material library and texture written beside an OBJ ``OUT.obj``."""
    path = Path(path)
    return path.with_suffix(".mtl"), path.with_suffix(".png")


def inputs_of(path: str | os.PathLike) -> list[Path]:
    """The material libraries and textures an OBJ names (those that exist), so nothing overwrites them."""
    path = Path(path)
    if path.suffix.lower() != ".obj" or not path.is_file():
        return []
    try:
        lines = [ln for ln in path.read_bytes().decode("utf-8", errors="replace").splitlines()
                 if ln.startswith("mtllib")]
        found = []
        for line in lines:
            mtl = _resolve(path.parent, line[len("mtllib"):].split("#", 1)[0])
            if mtl is not None:
                found.append(mtl)
                found.extend(m["map_Kd"] for m in _parse_mtl(mtl.read_text(errors="replace"), mtl).values()
                             if "map_Kd" in m)
        return found
    except (OSError, InputError):
        return []


def _rows(prefix: str, values: np.ndarray, fmt: str) -> str:
    import io

    if len(values) == 0:
        return ""
    buffer = io.StringIO()
    np.savetxt(buffer, values, fmt=f"{prefix} {fmt}")
    return buffer.getvalue().rstrip("\n")
