"""Every edit on the cow's head in one picture (the before/after figure of docs/edits.md).

    python examples/edit_gallery.py --out edit_outputs --image docs/images/edits_before_after.png
"""

import argparse
from pathlib import Path

from edit_common import cow_with_head_region, frame_of, render, save_panels

from edits import decimate, delete, extrude, remesh, select, stretch, subdivide


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="edit_outputs", help="folder for the meshes (default %(default)s)")
    parser.add_argument("--image", default=None, help="where to write the figure (default OUT/edits_gallery.png)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    cow = cow_with_head_region()
    edited = {
        "extrude 0.03": extrude(cow, 0.03),
        "stretch --soft 0 .05 .08": stretch(cow, (0, 0.05, 0.08), soft=True),
        "delete": delete(cow),
        "select": select(cow),
        "subdivide then extrude --soft": extrude(subdivide(cow, 1), 0.03, soft=True),
        "remesh 0.012": remesh(cow, 0.012),
        "decimate 1500": decimate(cow, 1500),
    }
    frame = frame_of(cow)
    triangles = {"remesh 0.012", "decimate 1500"}
    panels = [("before (region: head)", render(cow, frame=frame))]
    panels += [(title, render(hm, title in triangles, frame=frame)) for title, hm in edited.items()]
    image = save_panels(args.image or out / "edits_gallery.png", panels, columns=4)
    for i, hm in enumerate(edited.values()):
        hm.save(out / f"gallery_{i}.ply")
    print(f"wrote {image} and {len(edited)} meshes in {out}")


if __name__ == "__main__":
    main()
