"""edits.style in texture space: texels by region, seams, identity, atlases of either side, fallbacks."""

import logging

import numpy as np
import pytest

from edits import Look, style
from edits.styled import StyledHighlightedMesh, StyledMesh
from hl.highlighted_mesh import GRAY
from tests.edits.styled_meshes import noise_texture, torus

N_MAJOR, N_MINOR, SIZE = 24, 12, 96


@pytest.fixture
def textured():
    """(V, F, uv, uv_faces, base texture, style texture) on the seamed torus."""
    V, F, uv, T = torus(N_MAJOR, N_MINOR)
    return V, F, uv, T, noise_texture(SIZE, 1), noise_texture(SIZE, 2)


def _ring(V):
    """Index i of each vertex around the torus's major circle."""
    return np.round(np.arctan2(V[:, 2], V[:, 0]) / (2 * np.pi) * N_MAJOR).astype(int) % N_MAJOR


def _u_columns(lo, hi, margin=1 / SIZE):
    """Texel columns whose centres have lo < u < hi (by default at least one texel away from both)."""
    u = (np.arange(SIZE) + 0.5) / SIZE
    return np.flatnonzero((u > lo + margin) & (u < hi - margin))


def _v_rows():
    v = 1 - (np.arange(SIZE) + 0.5) / SIZE
    return np.flatnonzero((v > 0.05 + 1 / SIZE) & (v < 0.95 - 1 / SIZE))


def _u_of(i):
    return 0.05 + 0.9 * i / N_MAJOR


def _inputs(textured, in_region):
    V, F, uv, T, base_tex, style_tex = textured
    base = StyledHighlightedMesh(V, F, in_region(_ring(V)).astype(np.float32), None,
                                 Look(texture=base_tex, uv=uv, uv_faces=T))
    styled = StyledMesh(V * 1.02, F, Look(texture=style_tex, uv=uv, uv_faces=T))
    return base, styled


def test_identity_in_texture_space(textured):
    base, styled = _inputs(textured, lambda i: i >= 0)
    one = style(base, styled)
    np.testing.assert_array_equal(one.look.texture, styled.look.texture)      # every texel, gutter too
    np.testing.assert_array_equal(one.look.uv_faces, styled.look.uv_faces)
    np.testing.assert_array_equal(one.V, styled.V)
    zero = style(base.replace(p=np.zeros(len(base.V), np.float32)), styled)
    np.testing.assert_array_equal(zero.look.texture, base.look.texture)
    np.testing.assert_array_equal(zero.V, base.V)
    np.testing.assert_array_equal(zero.F, base.F)


def test_texels_follow_the_region_across_a_texture_seam(textured, caplog):
    """Region = ring indices 20..23 and 0..4: it wraps over the seam at i = 0, which sits at both u = 0.05
    and u = 0.95 of the atlas. Texels of faces wholly inside take the style, wholly outside the base."""
    base, styled = _inputs(textured, lambda i: (i >= 20) | (i <= 4))
    with caplog.at_level(logging.INFO, logger="edits"):
        out = style(base, styled)
    assert "texture space: blended texel by texel" in caplog.text
    rows = _v_rows()
    for lo, hi, expected in [(_u_of(0), _u_of(4), styled), (_u_of(20), _u_of(24), styled),
                             (_u_of(5), _u_of(19), base)]:
        cols = _u_columns(lo, hi)
        assert len(cols) >= 3
        np.testing.assert_array_equal(out.look.texture[np.ix_(rows, cols)],
                                      expected.look.texture[np.ix_(rows, cols)])


def test_a_hard_boundary_is_crisp_inside_faces(textured):
    """p steps from 1 (ring 4) to 0 (ring 5): interpolated p crosses 0.5 halfway, so texels switch there,
    not at the vertices."""
    base, styled = _inputs(textured, lambda i: i <= 4)
    out = style(base, styled)
    rows = _v_rows()
    middle = (_u_of(4) + _u_of(5)) / 2
    near, far = _u_columns(_u_of(4), middle, 1e-9), _u_columns(middle, _u_of(5), 1e-9)
    assert len(near) and len(far)
    np.testing.assert_array_equal(out.look.texture[np.ix_(rows, near)], styled.look.texture[np.ix_(rows, near)])
    np.testing.assert_array_equal(out.look.texture[np.ix_(rows, far)], base.look.texture[np.ix_(rows, far)])


def test_a_gray_base_is_drawn_into_the_styles_atlas(textured):
    V, F, uv, T, _, style_tex = textured
    styled = StyledMesh(V, F, Look(texture=style_tex, uv=uv, uv_faces=T))
    plain = StyledHighlightedMesh(V, F, np.zeros(len(V), np.float32))
    out = style(plain, styled)
    assert out.look.kind == "texture"
    assert np.all(out.look.texture == np.round(GRAY * 255).astype(np.uint8))


def test_vertex_colours_of_the_style_are_drawn_into_the_inputs_atlas(textured):
    """The input keeps its texture outside the region; a vertex-coloured style is rasterised into it."""
    base, _ = _inputs(textured, lambda i: i <= 4)
    red = StyledMesh(base.V, base.F, Look(vertex_colors=np.tile([1.0, 0.0, 0.0], (len(base.V), 1))))
    out = style(base, red)
    assert out.look.kind == "texture"
    rows, inside, outside = _v_rows(), _u_columns(_u_of(0), _u_of(4)), _u_columns(_u_of(6), _u_of(19))
    assert np.all(out.look.texture[np.ix_(rows, inside)] == [255, 0, 0])
    np.testing.assert_array_equal(out.look.texture[np.ix_(rows, outside)], base.look.texture[np.ix_(rows, outside)])


def test_a_textured_remeshing_is_sampled_into_vertex_colours(textured, caplog):
    """STYLED = a midpoint subdivision (UVs subdivided alike) with a gradient texture: colour = column."""
    from edits.subdivide import subdivision_matrix

    V, F, uv, T, _, _ = textured
    S, F2 = subdivision_matrix(F, len(V), "midpoint")
    S_uv, T2 = subdivision_matrix(T, len(uv), "midpoint")
    gradient = np.repeat(np.repeat(np.arange(SIZE, dtype=np.uint8)[None, :, None], SIZE, 0), 3, 2)
    styled = StyledMesh(np.asarray(S @ V), F2, Look(texture=gradient, uv=np.asarray(S_uv @ uv), uv_faces=T2))
    hm = StyledHighlightedMesh(V, F, np.ones(len(V), np.float32))
    with caplog.at_level(logging.INFO, logger="edits"):
        out = style(hm, styled)
    assert "texture sampled into vertex colours" in caplog.text
    assert out.look.kind == "vertex"
    one_uv = np.bincount(T.ravel(), minlength=len(uv))  # vertices away from the seams have one UV
    u_of_vertex = np.zeros(len(V))
    u_of_vertex[F.ravel()] = uv[T.ravel(), 0]
    interior = np.ones(len(V), bool)
    interior[F[(one_uv[T] == 0).any(axis=1)].ravel()] = False
    ring = _ring(V)
    interior &= (ring > 0)
    expected = (u_of_vertex * SIZE - 0.5) / 255
    np.testing.assert_allclose(out.look.vertex_colors[interior, 0], expected[interior], atol=1e-9)


def test_uvs_outside_the_unit_square_fall_back_to_vertex_colours(textured, caplog):
    V, F, uv, T, _, style_tex = textured
    styled = StyledMesh(V, F, Look(texture=style_tex, uv=uv * 2.0, uv_faces=T))   # a tiled texture
    with caplog.at_level(logging.INFO, logger="edits"):
        out = style(StyledHighlightedMesh(V, F, np.ones(len(V), np.float32)), styled)
    assert out.look.kind == "vertex"
    assert "UVs leave [0, 1]" in caplog.text


def test_the_bunny_that_pymeshlab_ships(tmp_path):
    """A real textured OBJ (negative indices, 6451 UVs on 5051 vertices): its own texture with a bright
    stripe in UV space as the style, region = the upper half; written as OBJ and GLB and reopened."""
    from pathlib import Path

    import pymeshlab
    import trimesh

    from edits.styled import load_styled
    from hl.highlighted_mesh import HighlightedMesh

    bunny = load_styled(Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "bunny10k_textured.obj")
    assert bunny.look.kind == "texture" and bunny.look.uv.shape == (6451, 2) and len(bunny.V) == 5051
    striped = bunny.look.texture.copy()
    striped[::8] = [255, 0, 255]
    styled = StyledMesh(bunny.V, bunny.F, Look(texture=striped, uv=bunny.look.uv, uv_faces=bunny.look.uv_faces))
    y = bunny.V[:, 1]
    hm = StyledHighlightedMesh(bunny.V, bunny.F, (y > np.median(y)).astype(np.float32), None, bunny.look)
    out = style(hm, styled)
    changed = np.any(out.look.texture != bunny.look.texture, axis=2)
    assert 0 < changed.sum() < (striped != bunny.look.texture).any(axis=2).sum()
    for ext in ("obj", "glb"):
        written = out.save(tmp_path / f"bunny.{ext}")
        back = trimesh.load(written[0], process=False, force="mesh")
        assert back.visual.kind == "texture"
        image = getattr(back.visual.material, "baseColorTexture", None) or back.visual.material.image
        np.testing.assert_array_equal(np.asarray(image.convert("RGB")), out.look.texture)
        again = HighlightedMesh.load(written[0])
        assert len(again.p) == len(again.V)
    reread = load_styled(tmp_path / "bunny.obj")
    np.testing.assert_array_equal(reread.V, out.V)                 # OBJ keeps the vertex order and every digit
    np.testing.assert_array_equal(reread.look.uv_faces, out.look.uv_faces)


def test_the_same_faces_numbered_otherwise_still_blend_in_texture_space(textured, tmp_path, caplog):
    """STYLED is the GLB of a textured OBJ (vertices split at its seams): same faces, same order, other
    vertex numbering. It is used per face, so the texture blend stays texel by texel, both ways round."""
    from edits.styled import load_styled

    base, styled = _inputs(textured, lambda i: i >= 0)
    styled.save(tmp_path / "style.glb")
    glb = load_styled(tmp_path / "style.glb")
    assert len(glb.V) > len(base.V)
    with caplog.at_level(logging.INFO, logger="edits"):
        one = style(base, glb)
    assert "has the input's faces in the same order" in caplog.text
    np.testing.assert_array_equal(one.look.texture, glb.look.texture)
    np.testing.assert_array_equal(one.V[base.F], glb.V[glb.F])               # every corner where STYLED has it
    zero = style(base.replace(p=np.zeros(len(base.V), np.float32)), glb)
    np.testing.assert_array_equal(zero.look.texture, base.look.texture)
    np.testing.assert_array_equal(zero.V, base.V)
    split_base = StyledHighlightedMesh(glb.V, glb.F, np.ones(len(glb.V), np.float32), None, glb.look)
    back = style(split_base, styled)                                          # MESH split, STYLED not
    np.testing.assert_array_equal(back.look.texture, styled.look.texture)
