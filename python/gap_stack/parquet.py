"""A small reader of the parquet files `gap-train export --format lerobot` writes, for machines
without pyarrow (Debian 12 has none): PLAIN, uncompressed data pages (v1) of REQUIRED BOOLEAN,
INT32, INT64, FLOAT and DOUBLE columns and REQUIRED lists of them. Anything else (other
encodings, compression, nulls, nesting) is a clear ParquetError, never a wrong answer. Files
written by other tools usually need pyarrow.

    from gap_stack.parquet import read_parquet
    cols = read_parquet("data/chunk-000/episode_000000.parquet")   # {name: numpy array}
    cols["observation.state"].shape                                 # (T, 7)
"""

import struct

import numpy as np

_DTYPES = {0: None, 1: "<i4", 2: "<i8", 4: "<f4", 5: "<f8"}  # 0 BOOLEAN: bit-packed


class ParquetError(ValueError):
    """Not a parquet file this reader understands; the message says why."""


class _Thrift:
    """Thrift's compact protocol, decoded into {field id: value} dicts."""

    def __init__(self, data, pos):
        self.b, self.pos = data, pos

    def byte(self):
        v = self.b[self.pos]
        self.pos += 1
        return v

    def varint(self):
        shift = result = 0
        while True:
            v = self.byte()
            result |= (v & 0x7F) << shift
            if v < 0x80:
                return result
            shift += 7
            if shift > 70:
                raise ParquetError("parquet: bad varint in the metadata")

    def zigzag(self):
        v = self.varint()
        return (v >> 1) ^ -(v & 1)

    def value(self, t):
        if t in (1, 2):
            return t == 1
        if t == 3:
            return struct.unpack("b", bytes([self.byte()]))[0]
        if t in (4, 5, 6):
            return self.zigzag()
        if t == 7:
            self.pos += 8
            return struct.unpack_from("<d", self.b, self.pos - 8)[0]
        if t == 8:
            n = self.varint()
            if self.pos + n > len(self.b):
                raise ParquetError("parquet: a string runs past the end of the file")
            self.pos += n
            return bytes(self.b[self.pos - n:self.pos])
        if t in (9, 10):
            h = self.byte()
            n, et = h >> 4, h & 0x0F
            if n == 15:
                n = self.varint()
            if n > len(self.b):
                raise ParquetError("parquet: a list longer than the file")
            return [self.value(et) if et not in (1, 2) else self.byte() == 1 for _ in range(n)]
        if t == 12:
            return self.struct()
        raise ParquetError("parquet: unsupported thrift type %d in the metadata" % t)

    def struct(self):
        out, last = {}, 0
        while True:
            h = self.byte()
            if h == 0:
                return out
            t, delta = h & 0x0F, h >> 4
            fid = last + delta if delta else self.zigzag()
            last = fid
            out[fid] = self.value(t)


def _levels(page, pos, count):
    """RLE / bit-packed hybrid levels of bit width 1 (4-byte length first): (levels, new pos)."""
    (n,) = struct.unpack_from("<I", page, pos)
    t, end = _Thrift(page, pos + 4), pos + 4 + n
    if end > len(page):
        raise ParquetError("parquet: levels run past the page")
    out = []
    while t.pos < end and len(out) < count:
        h = t.varint()
        if h & 1:  # bit-packed groups of 8
            bits = np.unpackbits(np.frombuffer(page, np.uint8, (h >> 1), t.pos), bitorder="little")
            out.extend(bits.tolist())
            t.pos += h >> 1
        else:
            out.extend([t.byte() & 1] * (h >> 1))
    if len(out) < count:
        raise ParquetError("parquet: fewer levels than values")
    return np.asarray(out[:count], np.uint8), end


def _column(data, meta, is_list):
    if meta.get(4, 0) != 0:
        raise ParquetError("parquet: compressed columns need pyarrow")
    ptype, total = meta[1], meta[5]
    if ptype not in _DTYPES:
        raise ParquetError("parquet: physical type %d needs pyarrow" % ptype)
    pos, parts, reps = meta[9], [], []
    while sum(len(p) for p in parts) < total:
        t = _Thrift(data, pos)
        h = t.struct()
        size, page = h[3], h.get(5)
        start, pos = t.pos, t.pos + size
        if h[1] != 0 or page is None or pos > len(data):
            raise ParquetError("parquet: only v1 data pages are read (no dictionaries)")
        if page[2] != 0:
            raise ParquetError("parquet: encoding %d needs pyarrow" % page[2])
        n, body = page[1], data[start:pos]
        if n < 1 or size < 0:
            raise ParquetError("parquet: a page of %d values" % n)
        q = 0
        if is_list:
            rep, q = _levels(body, q, n)
            dfn, q = _levels(body, q, n)
            if not dfn.all():
                raise ParquetError("parquet: empty lists or nulls need pyarrow")
            reps.append(rep)
        if ptype == 0:
            vals = np.unpackbits(np.frombuffer(body, np.uint8, (n + 7) // 8, q), bitorder="little")[:n].astype(bool)
        else:
            dt = np.dtype(_DTYPES[ptype])
            if q + n * dt.itemsize > len(body):
                raise ParquetError("parquet: a page shorter than its values")
            vals = np.frombuffer(body, dt, n, q)
        parts.append(vals)
    values = np.concatenate(parts) if parts else np.zeros(0)
    if not is_list:
        return values
    starts = np.flatnonzero(np.concatenate(reps) == 0)
    lengths = np.diff(np.append(starts, len(values)))
    if len(lengths) and (lengths != lengths[0]).any():
        raise ParquetError("parquet: lists of different lengths need pyarrow")
    return values.reshape(len(starts), -1)


def read_parquet(path):
    """{column name: numpy array} ((rows,) for scalars, (rows, n) for lists)."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 12 or data[:4] != b"PAR1" or data[-4:] != b"PAR1":
        raise ParquetError("parquet: %s is not a parquet file" % path)
    (n,) = struct.unpack_from("<I", data, len(data) - 8)
    if n > len(data) - 12:
        raise ParquetError("parquet: %s: footer longer than the file" % path)
    try:
        meta = _Thrift(data, len(data) - 8 - n).struct()
        schema = meta[2]
        cols, i = [], 1
        while i < len(schema):  # the root's children, depth first
            el = schema[i]
            name = el[4].decode()
            if el.get(5):  # a group: our lists are group (LIST) > repeated list > element
                if el.get(6) != 3 or el[5] != 1 or schema[i + 1].get(3) != 2 or schema[i + 2].get(5):
                    raise ParquetError("parquet: column %s: only plain lists are read" % name)
                cols.append((name, True))
                i += 3
            else:
                if el.get(3, 0) != 0:
                    raise ParquetError("parquet: column %s is nullable: needs pyarrow" % name)
                cols.append((name, False))
                i += 1
        out = {name: [] for name, _ in cols}
        for rg in meta[4]:
            for (name, is_list), cc in zip(cols, rg[1]):
                out[name].append(_column(data, cc[3], is_list))
        return {k: (np.concatenate(v) if len(v) != 1 else v[0]) for k, v in out.items()}
    except ParquetError:
        raise
    except (IndexError, KeyError, struct.error, TypeError, ValueError, AttributeError, RecursionError) as e:
        raise ParquetError("parquet: %s: malformed (%s: %s)" % (path, type(e).__name__, e)) from None
