"""segment(): argmax at λ = 0, clean parts along the crease at large λ, none label, user errors."""

import numpy as np
import pytest

from hl.errors import InputError
from segmentation import connected_parts, face_graph, segment


def test_zero_smoothness_is_the_per_face_argmax(sphere):
    V, F = sphere
    rng = np.random.default_rng(0)
    P = rng.random((len(V), 4)).astype(np.float32)
    P[:20] = 0.0            # faces no class claims: uniform after normalising
    P[20:40, 1:3] = 0.7     # exact ties between classes
    seg = segment(V, F, P, smoothness=0.0)
    expected = np.argmax(P[F].mean(axis=1), axis=1)
    assert seg.labels.dtype == np.int64
    assert np.array_equal(seg.labels, expected)
    assert np.array_equal(seg.argmax, expected)
    assert seg.energy_after == seg.energy_before


def test_large_smoothness_gives_two_clean_parts_along_the_crease(blobs, blob_maps):
    V, F = blobs
    seg = segment(V, F, blob_maps, names=["upper", "lower"], smoothness=1.0)
    g = face_graph(V, F)
    z = V[F].mean(1)[:, 2]
    assert connected_parts(seg.argmax, g.edges)[0] > 20          # the input is noisy
    assert connected_parts(seg.labels, g.edges)[0] == 2          # the output is two parts
    assert np.all(seg.labels[z > 0] == 0) and np.all(seg.labels[z < 0] == 1)  # split exactly at the crease
    assert seg.energy_after < seg.energy_before
    assert seg.area_share() == pytest.approx([0.5, 0.5], abs=1e-6)


def test_moderate_smoothness_denoises(blobs, blob_maps):
    V, F = blobs
    z = V[F].mean(1)[:, 2]
    truth = (z < 0.4).astype(int)  # where the (noisy) maps put the boundary
    seg = segment(V, F, blob_maps, smoothness=0.02)
    assert np.mean(seg.labels == truth) > 0.97
    assert np.mean(seg.argmax == truth) < 0.9


def test_none_label_claims_faces_below_one_half(sphere):
    V, F = sphere
    p = np.clip(V[:, 2], 0, 1).astype(np.float32)  # only the upper cap is claimed
    seg = segment(V, F, [p], names=["cap"], none_label=True, smoothness=0.0)
    assert seg.names == ["cap", "none"]
    face_p = p[F].mean(1)
    assert np.array_equal(seg.labels, np.where(face_p >= 0.5, 0, 1))


def test_min_part_merges_small_islands(blobs, blob_maps):
    V, F = blobs
    g = face_graph(V, F)
    noisy = segment(V, F, blob_maps, smoothness=0.0, min_part=0.0)
    cleaned = segment(V, F, blob_maps, smoothness=0.0, min_part=0.05)
    assert connected_parts(noisy.labels, g.edges)[0] > 20
    assert connected_parts(cleaned.labels, g.edges)[0] == 2
    assert cleaned.energy_final != cleaned.energy_after


def test_vertex_labels_follow_faces(blobs, blob_maps):
    V, F = blobs
    seg = segment(V, F, blob_maps, smoothness=1.0)
    vl = seg.vertex_labels()
    assert vl.shape == (len(V),) and vl.dtype == np.int64
    assert np.all(vl[V[:, 2] > 0.05] == 0) and np.all(vl[V[:, 2] < -0.05] == 1)


def test_user_mistakes_raise_input_error(sphere):
    V, F = sphere
    P = np.full((len(V), 2), 0.5, np.float32)
    with pytest.raises(InputError, match="names"):
        segment(V, F, P, names=["a"])
    with pytest.raises(InputError, match="twice"):
        segment(V, F, P, names=["a", "a"])
    with pytest.raises(InputError, match="vertices"):
        segment(V, F, P[:-1])
    with pytest.raises(InputError, match="vertices"):
        segment(V, F, [P[:, 0], P[:-3, 1]])
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        segment(V, F, P * 3)
    with pytest.raises(InputError, match="smoothness"):
        segment(V, F, P, smoothness=-1)
    with pytest.raises(InputError, match="reserved"):
        segment(V, F, P, names=["none", "b"], none_label=True)
