"""
Self-describing ``Float64MultiArray`` tables (DESIGN §3): the one codec for ``/ellipses``.

Perception encodes, the planner, replay and tests decode, the sim encodes its true obstacle
states with the same rules. Consumers look columns up by name, never by position.

Layout: ``dim[0] = (label, N, N*F)``, ``dim[1] = ('f1,f2,...', F, F)``, ``data_offset = 0``,
row-major data. An empty table (N = 0) is a valid message meaning "nothing there".
"""
from __future__ import annotations

from typing import Iterable, Sequence

from ellipsoid_common.track import (REQUIRED_TRACK_FIELDS, Track, TRACK_FIELDS,
                                    track_from_columns, track_to_row)
import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


class TableFormatError(ValueError):
    """A ``Float64MultiArray`` that does not follow the self-describing table layout."""


def encode_table(label: str, fields: Sequence[str], rows: np.ndarray | Iterable[Sequence[float]]
                 ) -> Float64MultiArray:
    """
    Encode ``rows`` (N x F) with named columns into a ``Float64MultiArray``.

    :param label: what a row is (``'ellipses'``, ``'obstacles'``).
    :param fields: the F column names; no commas inside a name.
    :param rows: N rows of F numbers.
    """
    table = np.asarray(list(rows) if not isinstance(rows, np.ndarray) else rows, dtype=np.float64)
    n_fields = len(fields)
    table = table.reshape(-1, n_fields) if table.size else np.zeros((0, n_fields))
    if table.shape[1] != n_fields:
        raise TableFormatError(f'rows have {table.shape[1]} columns, {n_fields} field names')
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=label, size=table.shape[0], stride=table.shape[0] * n_fields),
        MultiArrayDimension(label=','.join(fields), size=n_fields, stride=n_fields),
    ]
    msg.layout.data_offset = 0
    msg.data = table.ravel().tolist()
    return msg


def decode_table(msg: Float64MultiArray, required: Sequence[str] = ()
                 ) -> tuple[list[str], np.ndarray]:
    """
    Return ``(field_names, rows)`` of a self-describing table, checking its layout.

    :param required: names that must be present; :class:`TableFormatError` lists missing ones.
    :raises TableFormatError: on a layout that does not follow DESIGN §3.
    """
    dims = msg.layout.dim
    if len(dims) != 2:
        raise TableFormatError(f'expected 2 layout dims, got {len(dims)}')
    n_rows, n_fields = int(dims[0].size), int(dims[1].size)
    fields = [name.strip() for name in dims[1].label.split(',')] if dims[1].label else []
    if len(fields) != n_fields:
        raise TableFormatError(f'dim[1] names {len(fields)} fields but its size is {n_fields}')
    offset = int(msg.layout.data_offset)
    data = np.asarray(msg.data, dtype=np.float64)
    if data.size < offset + n_rows * n_fields:
        raise TableFormatError(f'data holds {data.size} values, layout needs '
                               f'{offset + n_rows * n_fields}')
    missing = [name for name in required if name not in fields]
    if missing:
        raise TableFormatError(f'missing field(s): {", ".join(missing)}')
    rows = data[offset:offset + n_rows * n_fields].reshape(n_rows, n_fields)
    return fields, rows


def encode_tracks(tracks: Sequence[Track]) -> Float64MultiArray:
    """Encode perception's tracks as the ``/ellipses`` message."""
    return encode_table('ellipses', TRACK_FIELDS, [track_to_row(t) for t in tracks])


def decode_tracks(msg: Float64MultiArray) -> list[Track]:
    """
    Decode an ``/ellipses`` message into tracks; rows with non-finite values are skipped.

    For the tools (replay, plots), which show what perception said. The planner does not drop
    rows: it classifies them (:func:`ellipsoid_planner.input_guard.classify_rows`: refuse the
    message, or keep a row as static with a margin) so that no obstacle vanishes.

    :raises TableFormatError: when the layout is wrong or a required field is missing.
    """
    fields, rows = decode_table(msg, REQUIRED_TRACK_FIELDS)
    known = [i for i, name in enumerate(fields) if name in TRACK_FIELDS]
    finite = np.all(np.isfinite(rows[:, known]), axis=1)     # one test on the whole table
    names = [fields[i] for i in known]
    return [track_from_columns(dict(zip(names, values)))
            for values in rows[np.ix_(finite, known)].tolist()]
