"""Decimate the cow to 1500 faces (pymeshlab quadric edge collapse); p follows.

Shell equivalent::

    hl-edit decimate cow.obj --probabilities cow_head.probabilities.npy --faces 1500 -o cow_1500.ply
"""

from edit_common import cow_with_head_region, output_folder, save_before_after, summary

from edits import decimate


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    small = decimate(cow, 1500)
    written = cow.save(out / "cow_head.ply") + small.save(out / "cow_1500.ply")
    written.append(save_before_after(out / "decimate_before_after.png", cow, small, "decimate 1500",
                                     show_triangles=True))
    summary("decimate", cow, small, written)


if __name__ == "__main__":
    main()
