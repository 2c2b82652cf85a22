"""Reading ``.npy`` files in plain Python (Blender's Python may have no numpy).

Only what hl writes is read: C-order arrays of float32, float64, int64, int32,
uint8 or bool. The header is parsed with :func:`ast.literal_eval` (never
unpickled); object arrays are refused.
"""

from __future__ import annotations

import ast
import struct
import sys
from array import array

MAGIC = b"\x93NUMPY"
#: numpy dtype (without byte order) -> array typecode of the same size.
_TYPECODES = {"f4": "f", "f8": "d", "i8": "q", "i4": "i", "u1": "B", "b1": "B", "u4": "I"}


class NpyError(ValueError):
    """A file that is not an ``.npy`` array this reader handles."""


def read_npy(path) -> tuple[array, tuple]:
    """The values (flat, C order) and shape of an ``.npy`` file.

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    values : array.array
        typecode ``'f'`` (float32), ``'d'`` (float64), ``'q'`` (int64), ``'i'``
        (int32), ``'I'`` (uint32) or ``'B'`` (uint8 and bool), in the machine's byte order.
    shape : tuple of int

    Raises
    ------
    NpyError
        Not an ``.npy`` file, a dtype other than the above, Fortran order, truncated data.
    """
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(MAGIC) or len(data) < 10:
        raise NpyError(f"{path}: not a .npy file")
    major = data[6]
    if major == 1:
        (header_len,), start = struct.unpack("<H", data[8:10]), 10
    elif major in (2, 3):
        (header_len,), start = struct.unpack("<I", data[8:12]), 12
    else:
        raise NpyError(f"{path}: unknown .npy format version {major}")
    try:
        header = ast.literal_eval(data[start:start + header_len].decode("latin1"))
        descr, fortran, shape = header["descr"], header["fortran_order"], tuple(header["shape"])
    except (ValueError, SyntaxError, KeyError, TypeError):
        raise NpyError(f"{path}: damaged .npy header") from None
    if not isinstance(descr, str) or descr[1:] not in _TYPECODES or descr[0] not in "<>|=":
        raise NpyError(f"{path}: unsupported dtype {descr!r}")
    if fortran and len(shape) > 1:
        raise NpyError(f"{path}: Fortran-ordered arrays are not supported")
    values = array(_TYPECODES[descr[1:]])
    count = 1
    for n in shape:
        count *= int(n)
    body = data[start + header_len:]
    size = values.itemsize * count
    if len(body) < size:
        raise NpyError(f"{path}: truncated ({len(body)} of {size} data bytes)")
    values.frombytes(body[:size])
    if values.itemsize > 1 and descr[0] in "<>" and (descr[0] == ">") != (sys.byteorder == "big"):
        values.byteswap()
    return values, shape
