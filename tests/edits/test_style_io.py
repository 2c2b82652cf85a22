"""Styled meshes on disk: what the loaders read (file order kept) and what every output format reopens with."""

import numpy as np
import pytest
from PIL import Image

from edits import Look
from edits.styled import StyledHighlightedMesh, load_styled
from hl.errors import InputError
from hl.highlighted_mesh import HighlightedMesh
from tests.edits.styled_meshes import noise_texture, torus


def _write_textured_obj(folder, V, F, uv, T, image, name="t"):
    """An OBJ + MTL + PNG written by hand, as another tool would."""
    Image.fromarray(image).save(folder / f"{name}.png")
    (folder / f"{name}.mtl").write_text(f"newmtl skin\nKd 0.6 0.6 0.6\nmap_Kd {name}.png\n")
    lines = [f"mtllib {name}.mtl"] + [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += [f"vt {float(u)!r} {float(v)!r}" for u, v in uv]
    lines += ["usemtl skin"] + [f"f {a + 1}/{ta + 1} {b + 1}/{tb + 1} {c + 1}/{tc + 1}"
                                for (a, b, c), (ta, tb, tc) in zip(F, T)]
    path = folder / f"{name}.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("layout", ["plain", "tabs and relative indices"])
def test_obj_texture_is_read_per_corner_in_file_order(tmp_path, layout):
    V, F, uv, T = torus(8, 6)
    image = noise_texture(16, 3)
    path = _write_textured_obj(tmp_path, V, F, uv, T, image)
    if layout != "plain":  # what the vectorised reader leaves to the line-by-line one
        lines = path.read_text().splitlines()
        k = next(i for i, line in enumerate(lines) if line.startswith("f "))
        a, b, c = F[0] - len(V)
        ta, tb, tc = T[0] - len(uv)
        lines[k] = f"f\t{a}/{ta} {b}/{tb} {c}/{tc}"
        path.write_text("\n".join(lines) + "\n")
    styled = load_styled(path)
    np.testing.assert_array_equal(styled.V, V)                  # one vertex per v line, seams not split
    np.testing.assert_array_equal(styled.F, F)
    np.testing.assert_array_equal(styled.look.uv, uv)
    np.testing.assert_array_equal(styled.look.uv_faces, T)
    np.testing.assert_array_equal(styled.look.texture, image)


def test_obj_vertex_colours_and_material_colours(tmp_path):
    V, F, _, _ = torus(6, 4)
    colors = np.random.default_rng(0).random((len(V), 3))
    path = tmp_path / "c.obj"
    path.write_text("\n".join([f"v {x} {y} {z} {r} {g} {b}" for (x, y, z), (r, g, b) in zip(V, colors)]
                              + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]) + "\n")
    np.testing.assert_allclose(load_styled(path).look.vertex_colors, colors, atol=1e-12)
    (tmp_path / "k.mtl").write_text("newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n")
    half = len(F) // 2
    faces = [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path = tmp_path / "k.obj"
    path.write_text("\n".join(["mtllib k.mtl", *[f"v {x} {y} {z}" for x, y, z in V], "usemtl red", *faces[:half],
                               "usemtl blue", *faces[half:]]) + "\n")
    look = load_styled(path).look
    assert look.kind == "corner"
    assert np.all(look.corner_colors[:half] == [1, 0, 0]) and np.all(look.corner_colors[half:] == [0, 0, 1])


def test_glb_and_ply_colours_written_by_trimesh(tmp_path):
    import trimesh

    V, F, _, _ = torus(6, 4)
    rng = np.random.default_rng(1)
    vc = rng.integers(0, 256, (len(V), 4), dtype=np.uint8)
    vc[:, 3] = 255
    trimesh.Trimesh(V, F, process=False, vertex_colors=vc).export(tmp_path / "v.glb")
    np.testing.assert_array_equal(np.round(load_styled(tmp_path / "v.glb").look.vertex_colors * 255), vc[:, :3])
    fc = rng.integers(0, 256, (len(F), 4), dtype=np.uint8)
    fc[:, 3] = 255
    trimesh.Trimesh(V, F, process=False, face_colors=fc).export(tmp_path / "f.ply")
    look = load_styled(tmp_path / "f.ply").look
    assert look.kind == "corner"
    np.testing.assert_array_equal(np.round(look.corner_colors[:, 1] * 255), fc[:, :3])
    uv = rng.random((len(V), 2))
    image = noise_texture(8, 4)
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(image))
    trimesh.Trimesh(V, F, process=False, visual=trimesh.visual.TextureVisuals(uv=uv, material=material)).export(
        tmp_path / "t.glb")
    look = load_styled(tmp_path / "t.glb").look
    np.testing.assert_array_equal(look.texture, image)
    np.testing.assert_allclose(look.uv, uv, atol=1e-6)          # glTF stores float32, trimesh flips v twice


def _two_textures(folder):
    (folder / "t.mtl").write_text("newmtl skin\nmap_Kd t.png\nnewmtl other\nmap_Kd u.png\n")
    (folder / "u.png").write_bytes((folder / "t.png").read_bytes())
    text = (folder / "t.obj").read_text()
    first, rest = text.split("\nf ", 1)
    (folder / "t.obj").write_text(first + "\nusemtl other\nf " + rest.replace("\nf ", "\nusemtl skin\nf ", 1))


def _face_without_vt(folder):
    lines = (folder / "t.obj").read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("f "))
    lines[k] = "f " + " ".join(corner.split("/")[0] for corner in lines[k].split()[1:])
    (folder / "t.obj").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("damage, message", [
    (lambda d: (d / "t.mtl").unlink(), "material library t.mtl: no such file"),
    (lambda d: (d / "t.png").unlink(), "texture t.png: no such file"),
    (lambda d: (d / "t.png").write_bytes(b"\x89PNG\r\n\x1a\n not really"), "cannot read the texture image"),
    (_two_textures, "one texture atlas"),
    (_face_without_vt, "1 of 96 faces lack texture coordinates"),
])
def test_unreadable_material_or_texture(tmp_path, damage, message):
    V, F, uv, T = torus(8, 6)
    path = _write_textured_obj(tmp_path, V, F, uv, T, noise_texture(16, 3))
    damage(tmp_path)
    with pytest.raises(InputError, match=message):
        load_styled(path)


LOOKS = ("vertex", "corner", "texture")


def _styled_hm(kind):
    V, F, uv, T = torus(10, 6)
    rng = np.random.default_rng(2)
    look = {"vertex": Look(vertex_colors=np.round(rng.random((len(V), 3)) * 255) / 255),
            "corner": Look(corner_colors=np.repeat((np.arange(len(F)) % 3 == 0)[:, None, None] * [1.0, 0.5, 0.0],
                                                   3, axis=1)),
            "texture": Look(texture=noise_texture(32, 5), uv=uv, uv_faces=T)}[kind]
    return StyledHighlightedMesh(V, F, (V[:, 0] > 0).astype(np.float32), None, look)


def _reopened_corner_rgb(path):
    """(m, 3, 3) uint8 colour at each face corner as trimesh reads the file (texture sampled at the corner)."""
    import trimesh

    mesh = trimesh.load(path, process=False, force="mesh")
    if mesh.visual.kind == "texture":
        image = getattr(mesh.visual.material, "baseColorTexture", None) or mesh.visual.material.image
        return mesh, np.asarray(image.convert("RGB")), mesh.visual.uv
    return mesh, np.asarray(mesh.visual.vertex_colors)[:, :3][mesh.faces], None


@pytest.mark.parametrize("kind", LOOKS)
@pytest.mark.parametrize("ext", ["ply", "obj", "glb", "gltf"])
def test_every_output_format_reopens_with_its_colours(tmp_path, kind, ext):
    hm = _styled_hm(kind)
    written = hm.save(tmp_path / f"out.{ext}")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in written)   # nothing else
    mesh, colours, uv = _reopened_corner_rgb(written[0])
    baked = kind == "texture" and ext == "ply"                     # PLY: the texture sampled into vertex colours
    assert mesh.visual.kind == ("texture" if kind == "texture" and not baked else "vertex")
    if uv is not None:
        np.testing.assert_array_equal(colours, hm.look.texture)
    elif baked:
        np.testing.assert_array_equal(colours, np.round(hm.look.vertex_rgb(hm.F, len(hm.V)) * 255)[hm.F])
    else:                                                          # corner colours stay crisp per face
        np.testing.assert_array_equal(colours, np.round(hm.look.corner_rgb(hm.F) * 255).astype(np.uint8))
    again = HighlightedMesh.load(written[0])                       # the p sidecar follows the file
    assert len(again.p) == len(again.V)
    if not (kind == "texture" and ext == "obj"):                   # trimesh splits an OBJ's seams, hl does not
        assert len(again.V) == len(mesh.vertices)
    n = len(hm.V)
    np.testing.assert_allclose(again.V[:n], hm.V, atol=1e-6)       # input vertices first, in order
    np.testing.assert_array_equal(again.p[:n], hm.p)
    if kind == "texture" and ext == "obj":
        assert [p.suffix for p in written[:3]] == [".obj", ".mtl", ".png"] and len(again.V) == n


@pytest.mark.parametrize("kind", ["vertex", "texture"])
@pytest.mark.parametrize("ext", ["ply", "obj", "glb"])
def test_meshlab_reads_the_colours_and_textures(tmp_path, kind, ext):
    """pymeshlab is MeshLab's own reader: vertex colours to the last bit, or UVs per face corner and the image."""
    import pymeshlab

    hm = _styled_hm(kind)
    path = hm.save(tmp_path / f"out.{ext}")[0]
    meshset = pymeshlab.MeshSet()
    meshset.load_new_mesh(str(path))
    mesh = meshset.current_mesh()
    if kind == "texture" and ext != "ply":
        assert mesh.has_wedge_tex_coord() and len(mesh.textures()) == 1
        return
    rgb = hm.look.vertex_rgb(hm.F, len(hm.V))
    np.testing.assert_array_equal(np.round(mesh.vertex_color_matrix()[:len(hm.V), :3] * 255), np.round(rgb * 255))


@pytest.mark.parametrize("ext", ["off", "stl"])
def test_formats_without_colours_say_so(tmp_path, ext, caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="edits"):
        _styled_hm("vertex").save(tmp_path / f"out.{ext}")
    assert "written without colours" in caplog.text
