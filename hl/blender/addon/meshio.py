"""Mesh data in and out of hl, in plain Python (no bpy, no numpy: testable anywhere).

The add-on writes the object's mesh as an OBJ itself, vertex for vertex in
Blender's order and polygon for polygon (hl's OBJ reader keeps every ``v``
line, loose vertices included, and splits an n-gon into the triangle fan
``(c0, ck, ck+1)``), so that hl's per-vertex outputs map back by index and
its per-triangle outputs (segmentation labels) map back through
:func:`triangle_polygons`. The file's bytes depend on the geometry alone, so
their sha256, which ``run.json`` records as ``mesh_sha256``, identifies the
geometry a run was made on.
"""

from __future__ import annotations

import hashlib
import re
import struct
from array import array

#: The paper's highlight blend (sRGB): p*HIGHLIGHT + (1-p)*GRAY (hl.highlighted_mesh, same numbers).
HIGHLIGHT = (204 / 255, 255 / 255, 0.0)
GRAY = (180 / 255, 180 / 255, 180 / 255)
#: First line of every exported file (fixed, so the bytes depend on the geometry only).
OBJ_HEADER = b"# hl Blender add-on: the object's local coordinates, vertices in Blender's order\n"
#: hl's up axes, named by the local axis that points up.
UP_AXES = ("x", "-x", "y", "-y", "z", "-z")


def obj_bytes(positions, loop_starts, loop_totals, loop_vertices) -> bytes:
    """An OBJ file of a mesh, vertices in the given order, polygons as polygons.

    Parameters
    ----------
    positions : sequence of float, length 3n
        Vertex coordinates, flat (x0, y0, z0, x1, ...), e.g. float32 from ``foreach_get("co")``.
    loop_starts, loop_totals : sequence of int, length m
        Each polygon's first corner and corner count (``MeshPolygon.loop_start``, ``loop_total``).
    loop_vertices : sequence of int
        Vertex index of each corner (``MeshLoop.vertex_index``).

    Returns
    -------
    bytes
        ``v`` lines with each coordinate's exact value (``repr`` of the double), then
        1-based ``f`` lines; no normals, UVs or names, so equal geometry gives equal bytes.
    """
    n = len(positions) // 3
    out = [OBJ_HEADER]
    coords = [repr(float(c)) for c in positions]
    out.append("".join(f"v {coords[3 * i]} {coords[3 * i + 1]} {coords[3 * i + 2]}\n" for i in range(n)).encode())
    one_based = [str(v + 1) for v in loop_vertices]
    out.append("".join("f " + " ".join(one_based[s:s + t]) + "\n"
                       for s, t in zip(loop_starts, loop_totals)).encode())
    return b"".join(out)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def n_triangles(loop_totals) -> int:
    """Triangles hl makes of these polygons (a fan of ``k - 2`` per ``k``-gon)."""
    return sum(int(t) - 2 for t in loop_totals)


def triangle_polygons(loop_totals) -> list[int]:
    """Polygon index of each triangle that hl's OBJ reader makes, in hl's face order.

    Parameters
    ----------
    loop_totals : sequence of int, length m
        Corner count of each polygon.

    Returns
    -------
    list of int, length ``n_triangles(loop_totals)``
    """
    owner = []
    for j, t in enumerate(loop_totals):
        owner.extend([j] * (int(t) - 2))
    return owner


def polygon_labels(triangle_labels, loop_totals, triangle_areas=None) -> list[int]:
    """One label per polygon from hl's per-triangle labels.

    A polygon whose triangles all carry one label gets it; a polygon whose fan
    was split between labels gets the label with the most area among its
    triangles (the most triangles without ``triangle_areas``; ties: the lower label).

    Parameters
    ----------
    triangle_labels : sequence of int, length ``n_triangles(loop_totals)``
    loop_totals : sequence of int, length m
    triangle_areas : sequence of float, optional

    Returns
    -------
    list of int, length m
    """
    labels, k = [], 0
    for t in loop_totals:
        count = int(t) - 2
        own = triangle_labels[k:k + count]
        if len(set(own)) == 1:
            labels.append(int(own[0]))
        else:
            weight: dict[int, float] = {}
            for i, label in enumerate(own):
                weight[int(label)] = weight.get(int(label), 0.0) + (triangle_areas[k + i] if triangle_areas else 1.0)
            labels.append(max(sorted(weight), key=lambda lab: weight[lab]))
        k += count
    return labels


def fan_areas(positions, loop_starts, loop_totals, loop_vertices) -> list[float]:
    """Area of each triangle of the fans hl makes (same order as :func:`triangle_polygons`)."""
    areas = []
    for s, t in zip(loop_starts, loop_totals):
        corners = loop_vertices[s:s + t]
        a = corners[0]
        ax, ay, az = positions[3 * a:3 * a + 3]
        for k in range(1, t - 1):
            b, c = corners[k], corners[k + 1]
            ux, uy, uz = positions[3 * b] - ax, positions[3 * b + 1] - ay, positions[3 * b + 2] - az
            vx, vy, vz = positions[3 * c] - ax, positions[3 * c + 1] - ay, positions[3 * c + 2] - az
            cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            areas.append(0.5 * (cx * cx + cy * cy + cz * cz) ** 0.5)
    return areas


def up_axis(world_to_local_z) -> str:
    """hl's ``--up`` for an object: the local axis closest to the world's up (+Z).

    Parameters
    ----------
    world_to_local_z : sequence of 3 float
        World +Z expressed in the object's local axes (the third row of the
        object's world rotation matrix).

    Returns
    -------
    str
        One of :data:`UP_AXES`: ``'z'`` for an unrotated object, ``'y'`` for an
        OBJ imported with Blender's default Y-up conversion (rotated 90 degrees about X).
    """
    k = max(range(3), key=lambda i: abs(world_to_local_z[i]))
    return ("-" if world_to_local_z[k] < 0 else "") + "xyz"[k]


def srgb_to_linear(c: float) -> float:
    """One sRGB channel in [0, 1] -> linear (what Blender's float colours hold)."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def linear_to_srgb(c: float) -> float:
    """Inverse of :func:`srgb_to_linear`."""
    return c * 12.92 if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055


def highlight_rgba_linear(p) -> array:
    """Blender float colours (linear RGBA, flat) of the paper's blend ``p*H + (1-p)*G``.

    Parameters
    ----------
    p : sequence of float, length n

    Returns
    -------
    array.array('f'), length 4n
    """
    out = array("f", bytes(16 * len(p)))
    for i, q in enumerate(p):
        for c in range(3):
            out[4 * i + c] = srgb_to_linear(GRAY[c] + q * (HIGHLIGHT[c] - GRAY[c]))
        out[4 * i + 3] = 1.0
    return out


def rgb_to_rgba_linear(rgb) -> array:
    """sRGB colours (flat, 3n, in [0, 1]) -> Blender float colours (linear RGBA, flat, 4n)."""
    n = len(rgb) // 3
    out = array("f", bytes(16 * n))
    for i in range(n):
        for c in range(3):
            out[4 * i + c] = srgb_to_linear(min(max(float(rgb[3 * i + c]), 0.0), 1.0))
        out[4 * i + 3] = 1.0
    return out


def hex_to_linear(color: str) -> tuple[float, float, float, float]:
    """'#1f77b4' -> linear RGBA (for ``Material.diffuse_color``)."""
    color = color.lstrip("#")
    return tuple(srgb_to_linear(int(color[i:i + 2], 16) / 255) for i in (0, 2, 4)) + (1.0,)


def safe_name(text: str) -> str:
    """A file-name-safe form of an object name or a prompt ('shin guards' -> 'shin_guards')."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text.strip()).strip("._")
    return name[:60] or "mesh"


class PlyError(ValueError):
    """A PLY file this reader cannot read."""


_PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h",
              "ushort": "H", "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I",
              "float": "f", "float32": "f", "double": "d", "float64": "d"}


def read_ply_positions(path) -> array:
    """The x, y, z of every vertex of a PLY file (ascii or binary), flat, as float64.

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    array.array('d'), length 3n, in the file's vertex order

    Raises
    ------
    PlyError
        Not a PLY file, no vertex element or no x/y/z, truncated data.
    """
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise PlyError(f"{path}: not a PLY file")
    body = data.index(b"\n", end) + 1
    fmt, elements = None, []  # elements: [name, count, [(name, type, list_count_type or None)]]
    for line in data[:end].decode("latin1").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]]))
            else:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]], None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PlyError(f"{path}: unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise PlyError(f"{path}: no vertex element")
    vertex = elements[names.index("vertex")]
    props = [p[0] for p in vertex[2]]
    if not all(c in props for c in "xyz") or any(p[2] for p in vertex[2]):
        raise PlyError(f"{path}: the vertex element has no x, y, z")
    xyz = [props.index(c) for c in "xyz"]
    out = array("d")
    if fmt == "ascii":
        tokens = data[body:].split()
        pos = 0
        for name, count, properties in elements:
            for _ in range(count):
                row = []
                for _pname, _ptype, list_type in properties:
                    if list_type:
                        k = int(tokens[pos])
                        pos += 1 + k
                        row.append(None)
                    else:
                        row.append(tokens[pos])
                        pos += 1
                if name == "vertex":
                    out.extend(float(row[i]) for i in xyz)
            if name == "vertex":
                return out
    order = "<" if fmt == "binary_little_endian" else ">"
    pos = body
    for name, count, properties in elements:
        if name == "vertex":
            record = struct.Struct(order + "".join(p[1] for p in properties))
            size = record.size * count
            if len(data) < pos + size:
                raise PlyError(f"{path}: truncated vertex data")
            for row in record.iter_unpack(data[pos:pos + size]):
                out.extend((row[xyz[0]], row[xyz[1]], row[xyz[2]]))
            return out
        for _ in range(count):  # an element before the vertices: step over it row by row
            for _pname, ptype, list_type in properties:
                if list_type:
                    k = struct.unpack_from(order + list_type, data, pos)[0]
                    pos += struct.calcsize(list_type) + k * struct.calcsize(ptype)
                else:
                    pos += struct.calcsize(ptype)
    raise PlyError(f"{path}: no vertex element")  # not reached


def same_positions(a, b, tolerance: float = 1e-6) -> bool:
    """Whether two flat coordinate arrays hold the same points, up to ``tolerance`` times the bounding box."""
    if len(a) != len(b) or not len(a):
        return len(a) == len(b)
    extent = max(max(a[c::3]) - min(a[c::3]) for c in range(3)) or 1.0
    limit = tolerance * extent
    return all(abs(x - y) <= limit for x, y in zip(a, b))
