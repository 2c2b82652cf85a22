"""Extrude the cow's head along its normals, hard and soft.

Shell equivalent (region saved beside the mesh as cow_head.probabilities.npy)::

    hl-edit extrude cow.obj --probabilities cow_head.probabilities.npy --distance 0.03 -o cow_extruded.ply
    hl-edit extrude cow.obj --probabilities cow_head.probabilities.npy --distance 0.03 --soft -o cow_soft.ply
"""

from edit_common import cow_with_head_region, frame_of, output_folder, render, save_panels, summary

from edits import extrude


def main():
    out = output_folder(__doc__.splitlines()[0])
    cow = cow_with_head_region()
    frame = frame_of(cow)  # one camera frame for every panel
    written = cow.save(out / "cow_head.ply")
    hard = extrude(cow, 0.03)                 # p >= 0.5 moves 3% of the diagonal
    soft = extrude(cow, 0.03, soft=True)      # each vertex moves p * 3%
    written += hard.save(out / "cow_extruded.ply") + soft.save(out / "cow_extruded_soft.ply")
    written.append(save_panels(out / "extrude_before_after.png",
                               [("before", render(cow, frame=frame)),
                                ("extrude 0.03", render(hard, frame=frame)),
                                ("extrude 0.03 --soft", render(soft, frame=frame))]))
    summary("extrude", cow, hard, written)


if __name__ == "__main__":
    main()
