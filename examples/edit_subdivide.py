"""Subdivide the cow (Loop and midpoint); p rides along on the new vertices.

Without a field (as here) p on new vertices comes from the subdivision
matrix; with a saved field (``--run``/``--from`` a highlight) it is queried.

Shell equivalent::

    hl-edit subdivide cow.obj --probabilities cow_head.probabilities.npy --levels 1 --method loop -o cow_loop.ply
"""

from edit_common import frame_of, cow_with_head_region, output_folder, render, save_panels, summary

from edits import subdivide


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    frame = frame_of(cow)  # one camera frame for every panel
    loop = subdivide(cow, 1, "loop")
    midpoint = subdivide(cow, 1, "midpoint")
    written = cow.save(out / "cow_head.ply") + loop.save(out / "cow_loop.ply")
    written += midpoint.save(out / "cow_midpoint.ply")
    written.append(save_panels(out / "subdivide_before_after.png",
                               [("before", render(cow, True, frame=frame)),
                                ("subdivide loop", render(loop, True, frame=frame)),
                                ("subdivide midpoint", render(midpoint, True, frame=frame))]))
    summary("subdivide", cow, loop, written)


if __name__ == "__main__":
    main()
