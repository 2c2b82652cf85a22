"""Transfer the head region onto another meshing of the cow.

The other meshing here is a coarse isotropic remesh written to a file, as a
user would have it from another tool; ``transfer`` gives its vertices p.

Shell equivalent::

    hl-edit transfer cow.obj --probabilities cow_head.probabilities.npy --to cow_other.obj -o cow_other_head.ply
"""

from edit_common import cow_with_head_region, output_folder, save_before_after, summary

from edits import transfer_to_file
from edits.meshlab import run_filter
from hl.highlighted_mesh import write_mesh


def main():
    import pymeshlab

    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    V, F = run_filter(cow.V, cow.F, "meshing_isotropic_explicit_remeshing",
                      targetlen=pymeshlab.PercentageValue(2.5), iterations=5)   # 2.5% of the diagonal
    other = write_mesh(out / "cow_other.obj", V, F)
    moved = transfer_to_file(cow, other)
    written = cow.save(out / "cow_head.ply") + [other] + moved.save(out / "cow_other_head.ply")
    written.append(save_before_after(out / "transfer_before_after.png", cow, moved, "transferred",
                                     show_triangles=True))
    summary("transfer", cow, moved, written)


if __name__ == "__main__":
    main()
