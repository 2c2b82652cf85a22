"""Remesh the cow isotropically (pymeshlab); p is interpolated onto the new vertices.

Shell equivalent::

    hl-edit remesh cow.obj --probabilities cow_head.probabilities.npy --edge-length 0.012 -o cow_remeshed.ply
"""

from edit_common import cow_with_head_region, output_folder, save_before_after, summary

from edits import remesh


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    remeshed = remesh(cow, 0.012)                 # target edge: 1.2% of the bounding-box diagonal
    written = cow.save(out / "cow_head.ply") + remeshed.save(out / "cow_remeshed.ply")
    written.append(save_before_after(out / "remesh_before_after.png", cow, remeshed, "remesh 0.012",
                                     show_triangles=True))
    summary("remesh", cow, remeshed, written)


if __name__ == "__main__":
    main()
