"""The one error type for user mistakes.

Everything a user can get wrong (a missing file, a corrupt mesh, a
probabilities file of the wrong length, an unknown CLIP model, weights that
cannot be fetched) raises :class:`InputError`. The command-line entry points
print its message as one line and exit with code 2; any other exception is a
bug and keeps its traceback.
"""


class InputError(ValueError):
    """A problem with what the user asked for or passed in (exit code 2)."""
