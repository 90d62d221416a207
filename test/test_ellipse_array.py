"""The /ellipses codec (ellipsoid_nav/ellipse_array.py): message classes only, no node."""
import math

from ellipsoid_common.track import REQUIRED_TRACK_FIELDS, Track, TRACK_FIELDS, track_to_row
from ellipsoid_nav.ellipse_array import (decode_table, decode_tracks, encode_table,
                                         encode_tracks, TableFormatError)
import numpy as np
import pytest

TRACKS = [Track(id=i, stamp=2.5, cx=float(i), cy=-1.0, r1=0.3, r2=0.6, theta=0.1, vx=0.5,
                var_vx=0.01, age=3) for i in range(5)]


def test_tracks_survive_a_round_trip():
    assert decode_tracks(encode_tracks(TRACKS)) == TRACKS
    assert decode_tracks(encode_tracks([])) == []


def test_the_tools_decoder_skips_non_finite_rows():
    rows = np.array([track_to_row(t) for t in TRACKS])
    rows[1, TRACK_FIELDS.index('r1')] = math.nan
    rows[3, TRACK_FIELDS.index('age')] = math.inf
    decoded = decode_tracks(encode_table('ellipses', TRACK_FIELDS, rows))
    assert [t.id for t in decoded] == [0, 2, 4]


def test_columns_are_found_by_name_in_any_order():
    fields = list(reversed(REQUIRED_TRACK_FIELDS))
    rows = [[getattr(t, name) for name in fields] for t in TRACKS]
    decoded = decode_tracks(encode_table('ellipses', fields, rows))
    assert [(t.id, t.cx, t.age) for t in decoded] == [(t.id, t.cx, 1) for t in TRACKS]


def test_a_wrong_layout_or_missing_field_is_refused():
    msg = encode_table('ellipses', ['id', 'cx'], [[1.0, 2.0]])
    with pytest.raises(TableFormatError, match='missing field'):
        decode_table(msg, REQUIRED_TRACK_FIELDS)
    msg.data = [1.0]
    with pytest.raises(TableFormatError, match='data holds 1 values'):
        decode_table(msg)
