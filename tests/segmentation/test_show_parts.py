"""hl.show of an hl-segment folder: one mesh per part in the 3D page, the legend's colours in the picture."""

from __future__ import annotations

import base64
import html
import io
import re

import numpy as np

import hl
from hl.viewer import notebook
from segmentation import segment
from segmentation.export import class_colors


def scene_messages(bundle: dict) -> list[dict]:
    """The viser messages inlined in the page (viser's scene serialisation: zstd over msgpack)."""
    import msgspec
    import zstandard

    page = html.unescape(re.search(r'srcdoc="([^"]*)"', bundle["text/html"]).group(1))
    data = base64.b64decode(re.search(r'__VISER_EMBED_DATA__="([^"]+)"', page).group(1))
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return [message for _, message in msgspec.msgpack.decode(inner[8:8 + n])["messages"]]


def test_show_segmentation_folder(tmp_path):
    from PIL import Image

    cow = hl.load_mesh(hl.example_mesh("cow"))
    z = cow.V[:, 2]
    P = np.stack([z > 0.52, (z <= 0.52) & (z > -0.3), z <= -0.3], axis=1).astype(np.float32)
    seg = segment(cow.V, cow.F, P, names=["front", "middle", "back"])
    seg.save(tmp_path / "seg")
    bundle = notebook.mesh_view(tmp_path / "seg", mode="3d")._repr_mimebundle_()
    meshes = [m for m in scene_messages(bundle) if m["type"] == "MeshMessage"]
    assert sorted(m["name"] for m in meshes) == [f"/items/0/parts/{k}" for k in range(3)]
    colors = class_colors(seg.names)[:, :3]
    for m in meshes:
        k = int(m["name"].rsplit("/", 1)[1])
        assert tuple(m["props"]["color"]) == tuple(int(c) for c in colors[k])
    pixels = np.asarray(Image.open(io.BytesIO(base64.b64decode(bundle["image/png"]))).convert("RGB")).astype(int)
    for k in range(3):  # each part's colour, shaded, appears: hue ratios survive the head-light shading
        rgb = colors[k].astype(float)
        ratio = pixels / np.maximum(pixels.sum(-1, keepdims=True), 1)
        near = np.abs(ratio - rgb / rgb.sum()).sum(-1) < 0.03
        assert near.sum() > 500, seg.names[k]
