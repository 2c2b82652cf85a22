"""Select the cow's head: keep only faces whose three vertices are in the region.

Shell equivalent::

    hl-edit select cow.obj --probabilities cow_head.probabilities.npy -o cow_head_only.ply
"""

from edit_common import cow_with_head_region, output_folder, save_before_after, summary

from edits import select


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    head = select(cow)
    written = cow.save(out / "cow_head.ply") + head.save(out / "cow_head_only.ply")
    written.append(save_before_after(out / "select_before_after.png", cow, head, "select"))
    summary("select", cow, head, written)


if __name__ == "__main__":
    main()
