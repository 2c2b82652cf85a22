"""What the network cannot draw: offsets on the surface that make the clicks' decisions hold.

The paper's field is smooth in space (no positional encoding), so it cannot
put two neighbouring vertices on opposite sides, and a click next to a true
edge, or a spread that ends one ring short of one, asks for exactly that.
After the optimisation, every vertex a click decides (``ClickTargets.decided``:
the click itself, and where its spread has full weight no deeper than the
click lies: the stretch the surface evidence puts on the click's side; and,
where the refinement's guard kept the source network, the moves the optimised
network made within the clicks' reach: ``Guard.reached_moves`` in
:mod:`hl.refine.guard`) that the field still puts on the other side gets a
log-odds offset onto the click's side, as far past the threshold as it was
short of it and at least :data:`MARGIN`. Where the evidence fades (deeper
than the click, towards the end of its reach or an opposite click) the
network decides. The offsets are stored with the field as a
:class:`~hl.field_correction.SurfaceCorrection` and carried by later
refinements; they touch no vertex a click does not decide.
"""

from __future__ import annotations

import numpy as np

from .neighbourhood import ClickTargets

#: A corrected vertex ends at least this far (log-odds) past the threshold on its click's side.
MARGIN = 3.0


def click_offsets(z: np.ndarray, targets: ClickTargets, level: float) -> np.ndarray:
    """Log-odds offsets (n,) float32 that put every vertex the clicks decide on its click's side.

    Parameters
    ----------
    z : (n,) float array
        The field's log-odds at every vertex after the optimisation (its correction so far included).
    targets : ClickTargets
        What the clicks reach and decide, with their labels.
    level : float
        The threshold in log-odds (``log(t / (1 - t))``): a vertex is in where ``z >= level``.

    Returns
    -------
    (n,) float32
        0 wherever the field already agrees (or no click decides).
    """
    z = np.asarray(z, np.float64)
    offsets = np.zeros(len(z), np.float32)
    vertices, inside = targets.vertices[targets.decided], targets.targets[targets.decided] > 0.5
    short = z[vertices] - level  # >= 0: in
    wrong = np.where(inside, short < 0, short >= 0)
    aim = level + np.where(inside, 1.0, -1.0) * np.maximum(np.abs(short), MARGIN)
    offsets[vertices[wrong]] = (aim - z[vertices])[wrong]
    return offsets
