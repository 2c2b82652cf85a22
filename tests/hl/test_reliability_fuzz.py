"""Fuzzing the readers: whatever the bytes, the only exception is InputError.

Random bytes, random truncations and byte flips of valid files, and random
numeric garbage go into the mesh loaders and validator and into the
probability-file reader. Anything they return must be valid (finite
float64 vertices, int64 faces in range; float32 probabilities in [0, 1]).
Budgeted to a few seconds per test (the whole module well under 2 minutes
on 2 cores).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings, strategies as st

from hl.errors import InputError
from hl.mesh import _read_obj_fast, _read_obj_lines, load_mesh, validate_mesh
from hl.probabilities import load_probabilities, validate_probabilities

#: CI runs a fixed, derandomised 200 examples per test; HL_FUZZ_EXAMPLES=5000 explores (random seeds) locally.
_EXPLORE = int(os.environ.get("HL_FUZZ_EXAMPLES", "0"))
FUZZ = settings(max_examples=_EXPLORE or 200, deadline=None, derandomize=not _EXPLORE,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MESH_SUFFIXES = [".obj", ".ply", ".off", ".glb", ".stl"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def valid_files(folder):
    """The bytes of one small valid mesh in every format (ascii and binary PLY and STL)."""
    m = trimesh.creation.icosphere(subdivisions=1)
    m = trimesh.Trimesh(m.vertices, m.faces, process=False)
    files = {}
    for suffix, kwargs in [(".obj", {}), (".ply", {}), (".off", {}), (".glb", {}), (".stl", {}),
                           (".ply", {"encoding": "ascii"}), (".stl", {"file_type": "stl_ascii"})]:
        data = m.export(file_type=kwargs.pop("file_type", suffix[1:]), **kwargs)
        files[f"{suffix}{len(files)}"] = (suffix, data.encode() if isinstance(data, str) else data)
    return files


def _check_mesh(path: Path) -> None:
    """load_mesh either returns a valid mesh or raises InputError; nothing else escapes."""
    try:
        mesh = load_mesh(path)
    except InputError as exc:
        assert "\n" not in str(exc).strip() or str(exc).count("\n") < 3  # a message, not a dump
        return
    assert mesh.V.dtype == np.float64 and mesh.V.ndim == 2 and mesh.V.shape[1] == 3
    assert mesh.F.dtype == np.int64 and mesh.F.ndim == 2 and mesh.F.shape[1] == 3 and len(mesh.F)
    assert np.isfinite(mesh.V).all()
    assert mesh.F.min() >= 0 and mesh.F.max() < len(mesh.V)


def _write(folder: Path, suffix: str, data: bytes) -> Path:
    path = folder / f"fuzz{suffix}"
    path.write_bytes(data)
    return path


# ----------------------------------------------------------------------------- meshes

@FUZZ
@given(suffix=st.sampled_from(MESH_SUFFIXES), data=st.binary(min_size=1, max_size=2000))
def test_random_bytes(folder, suffix, data):
    _check_mesh(_write(folder, suffix, data))


@FUZZ
@given(suffix=st.sampled_from(MESH_SUFFIXES), head=st.sampled_from([b"ply\n", b"glTF", b"OFF\n", b"v 0 0 0\n",
                                                                    b"solid x\n", b"ply\nformat ascii 1.0\n"]),
       data=st.binary(max_size=1000))
def test_random_bytes_behind_a_plausible_header(folder, suffix, head, data):
    _check_mesh(_write(folder, suffix, head + data))


@FUZZ
@given(data=st.data())
def test_truncations_and_byte_flips_of_valid_files(folder, valid_files, data):
    key = data.draw(st.sampled_from(sorted(valid_files)))
    suffix, content = valid_files[key]
    cut = data.draw(st.integers(1, len(content)))
    mutated = bytearray(content[:cut])
    for _ in range(data.draw(st.integers(0, 4))):
        position = data.draw(st.integers(0, len(mutated) - 1))
        mutated[position] = data.draw(st.integers(0, 255))
    _check_mesh(_write(folder, suffix, bytes(mutated)))


NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                   st.sampled_from(["nan", "inf", "-inf", "1e400", "0x10", "1,5", "", "-"]))


@FUZZ
@given(vertices=st.lists(st.lists(NUMBER, min_size=0, max_size=5), max_size=12),
       faces=st.lists(st.lists(st.one_of(st.integers(-15, 15), st.sampled_from(["1/2", "3//4", "x", "0", "-1/-1"])),
                               min_size=0, max_size=6), max_size=12),
       noise=st.lists(st.sampled_from(["vt 0 0", "vn 0 0 1", "o part", "g g1", "usemtl m", "# c", "s 1", "l 1 2",
                                       "f", "v", "\t", "v\t0\t0\t0"]), max_size=4))
def test_obj_numeric_garbage(folder, vertices, faces, noise):
    lines = [" ".join(["v", *map(str, v)]) for v in vertices]
    lines += [" ".join(["f", *map(str, f)]) for f in faces]
    lines += noise
    _check_mesh(_write(folder, ".obj", "\n".join(lines).encode()))


@FUZZ
@given(V=st.lists(st.tuples(*[st.floats(-1e3, 1e3)] * 3), min_size=3, max_size=30), data=st.data())
def test_obj_fast_reader_matches_line_reader(V, data):
    """The vectorised OBJ path gives exactly what the line-by-line reader gives."""
    F = data.draw(st.lists(st.tuples(*[st.integers(0, len(V) - 1)] * 3), min_size=1, max_size=40))
    slashes = data.draw(st.sampled_from(["", "/1", "//1", "/1/1"]))
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in V)
    text += "".join(f"f {a + 1}{slashes} {b + 1}{slashes} {c + 1}{slashes}\n" for a, b, c in F)
    fast = _read_obj_fast(text)
    slow = _read_obj_lines(text, Path("x.obj"))
    assert fast is not None
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1]) and fast[2] == slow[2] == 0


ARRAY = st.one_of(
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4), max_size=8),
    st.lists(st.lists(st.integers(-2**63, 2**64 - 1), min_size=0, max_size=4), max_size=8),
    st.lists(st.floats(), max_size=6),
    st.just([]), st.just(None), st.just("text"), st.just([["a", "b", "c"]]))


@FUZZ
@given(V=ARRAY, F=ARRAY)
def test_validate_mesh_numeric_garbage(V, F):
    try:
        mesh = validate_mesh(V, F)
    except InputError:
        return
    assert np.isfinite(mesh.V).all() and mesh.F.min() >= 0 and mesh.F.max() < len(mesh.V)


# ----------------------------------------------------------------------------- probability files

@pytest.fixture(scope="module")
def valid_npy():
    out = []
    for array in (np.linspace(0, 1, 20, dtype=np.float32), np.zeros(20, bool), np.full((20, 1), 0.5),
                  np.asfortranarray(np.full(20, 0.25, ">f8"))):
        buffer = io.BytesIO()
        np.save(buffer, array)
        out.append(buffer.getvalue())
    return out


def _check_probabilities(path: Path, n: int | None) -> None:
    try:
        p = load_probabilities(path, n)
    except InputError:
        return
    assert p.dtype == np.float32 and p.ndim == 1 and np.isfinite(p).all()
    assert (p >= 0).all() and (p <= 1).all()
    assert n is None or len(p) == n


@FUZZ
@given(data=st.binary(max_size=600), n=st.one_of(st.none(), st.integers(0, 30)))
def test_probability_file_random_bytes(folder, data, n):
    _check_probabilities(_write(folder, ".npy", data), n)


@FUZZ
@given(data=st.data(), n=st.one_of(st.none(), st.just(20), st.integers(0, 30)))
def test_probability_file_truncations_and_flips(folder, valid_npy, data, n):
    content = data.draw(st.sampled_from(valid_npy))
    cut = data.draw(st.integers(0, len(content)))
    mutated = bytearray(content[:cut])
    for _ in range(data.draw(st.integers(0, 4)) if mutated else 0):
        mutated[data.draw(st.integers(0, len(mutated) - 1))] = data.draw(st.integers(0, 255))
    _check_probabilities(_write(folder, ".npy", bytes(mutated)), n)


HEADER_VALUES = st.fixed_dictionaries({
    "descr": st.sampled_from(["<f4", "<f8", "|b1", "<i8", "|O", "<U3", "|V0", "<c8", "S0", "<m8", "bogus"]),
    "fortran_order": st.sampled_from([False, True, 1, "no"]),
    "shape": st.one_of(st.tuples(st.integers(-5, 10**12)), st.tuples(st.integers(0, 30), st.integers(-1, 3)),
                       st.just(()), st.just("20"))})


@FUZZ
@given(header=HEADER_VALUES, body=st.binary(max_size=200))
def test_probability_file_forged_headers(folder, header, body):
    """Headers that lie about dtype or size (e.g. promise 10^12 values) never allocate or unpickle."""
    text = repr(header).encode() + b" "
    text += b" " * (-(len(text) + 11) % 64) + b"\n"
    data = b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text + body
    _check_probabilities(_write(folder, ".npy", data), None)


@FUZZ
@given(values=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 3),
                                 st.booleans()), max_size=20),
       n=st.one_of(st.none(), st.integers(0, 20)))
def test_validate_probabilities_numeric_garbage(values, n):
    try:
        p = validate_probabilities(values, n)
    except InputError:
        return
    assert p.dtype == np.float32 and np.isfinite(p).all() and ((p >= 0) & (p <= 1)).all()
