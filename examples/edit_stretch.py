"""Stretch the cow's head forwards and up, hard and soft.

Shell equivalent::

    hl-edit stretch cow.obj --probabilities cow_head.probabilities.npy --offset 0 0.05 0.08 --soft -o cow_stretched.ply
"""

from edit_common import frame_of, cow_with_head_region, output_folder, render, save_panels, summary

from edits import stretch


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    frame = frame_of(cow)  # one camera frame for every panel
    offset = (0.0, 0.05, 0.08)                     # fractions of the bounding-box diagonal
    hard = stretch(cow, offset)
    soft = stretch(cow, offset, soft=True)         # the neck stretches smoothly
    written = cow.save(out / "cow_head.ply") + hard.save(out / "cow_stretched.ply")
    written += soft.save(out / "cow_stretched_soft.ply")
    written.append(save_panels(out / "stretch_before_after.png",
                               [("before", render(cow, frame=frame)),
                                ("stretch", render(hard, frame=frame)),
                                ("stretch --soft", render(soft, frame=frame))]))
    summary("stretch", cow, soft, written)


if __name__ == "__main__":
    main()
