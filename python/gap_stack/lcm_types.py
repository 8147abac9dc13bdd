"""Our LCM message types by fingerprint, decoded so that Python accepts exactly the messages
the hardened C++ decode() accepts (cmake/HardenLcmDecode.cmake, python/harden_lcm_python.cmake).

The types are the package `gap` that `lcm-gen -p` writes into build/python (the build target
gap_lcmtypes_python); put that folder on PYTHONPATH or pass it to `load_types()`.
"""

import importlib
import inspect
import struct
import sys

_TYPES = None


class DecodeError(ValueError):
    """A payload that is not a valid message of the type its fingerprint names."""


class _StrictBuffer:
    """What the generated decode() reads from: a short or negative read raises instead of
    returning fewer bytes (io.BytesIO would hand a hostile length the rest of the payload)."""

    __slots__ = ("_data", "pos")

    def __init__(self, data):
        self._data = data
        self.pos = 0

    def read(self, n):
        if n < 0 or self.pos + n > len(self._data):
            raise DecodeError("payload too short")
        out = self._data[self.pos:self.pos + n]
        self.pos += n
        return out


def load_types(path=None):
    """{fingerprint (8 bytes): class} of every generated type in package `gap`.

    `path`: the folder holding `gap/` (e.g. build/python), prepended to sys.path.
    Raises ImportError with the fix when the generated types cannot be found."""
    global _TYPES
    if _TYPES is not None and path is None:
        return _TYPES
    if path is not None and str(path) not in sys.path:
        sys.path.insert(0, str(path))
    try:
        gap = importlib.import_module("gap")
    except ImportError as e:
        raise ImportError("gap_stack: the generated LCM types (package gap) are not on the path: build the "
                          "target gap_lcmtypes_python and add build/python to PYTHONPATH (docs/python.md)") from e
    types = {}
    for _, cls in inspect.getmembers(gap, inspect.isclass):
        fp = getattr(cls, "_get_packed_fingerprint", None)
        if fp is not None:
            types[fp()] = cls
    if not types:
        raise ImportError("gap_stack: package gap at %s holds no LCM types" % getattr(gap, "__file__", "?"))
    _TYPES = types
    return types


def type_of(data, types=None):
    """The class whose fingerprint starts `data`, or None (not one of our types)."""
    types = load_types() if types is None else types
    return types.get(bytes(data[:8])) if len(data) >= 8 else None


def decode(data, types=None):
    """The message in `data` (bytes-like). Raises DecodeError if its fingerprint is not one of
    ours, it is short or malformed, or bytes are left over (as LCM's C++ handlers require)."""
    data = bytes(data)
    cls = type_of(data, types)
    if cls is None:
        raise DecodeError("unknown fingerprint")
    buf = _StrictBuffer(data)
    try:
        msg = cls.decode(buf)
    except DecodeError:
        raise
    except (struct.error, ValueError, OverflowError, IndexError, TypeError, MemoryError) as e:
        raise DecodeError("malformed %s: %s" % (cls.__name__, e)) from None
    if buf.pos != len(data):
        raise DecodeError("%d bytes left over after %s" % (len(data) - buf.pos, cls.__name__))
    return msg
