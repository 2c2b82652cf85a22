"""Delete the cow's head: remove region vertices and every face that uses one.

Shell equivalent::

    hl-edit delete cow.obj --probabilities cow_head.probabilities.npy -o cow_headless.ply
"""

from edit_common import cow_with_head_region, output_folder, save_before_after, summary

from edits import delete


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    headless = delete(cow)
    written = cow.save(out / "cow_head.ply") + headless.save(out / "cow_headless.ply")
    written.append(save_before_after(out / "delete_before_after.png", cow, headless, "delete"))
    summary("delete", cow, headless, written)


if __name__ == "__main__":
    main()
