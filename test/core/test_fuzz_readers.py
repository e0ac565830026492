"""Fuzzing the readers: truncated, corrupted and random files.

Fuzzing the readers: truncated, corrupted and random files give one clear error type (or,
for bags, a readable prefix with the problem reported) - never a hang, a crash or garbage.
"""

from pathlib import Path

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

from tissue_sim_ros.core.io.bag_read import BagError, BagReader
from tissue_sim_ros.core.io.data import DataError, read_measurements_csv, read_trajectory_csv


GOLDEN = Path(__file__).resolve().parents[1] / 'data' / 'golden' / 'sine' / 'sine_0.mcap'
ORIGINAL = GOLDEN.read_bytes()
FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _read_all(path):
    try:
        r = BagReader(path)
        msgs = list(r.messages(decode=True))
    except BagError as exc:
        assert str(exc)
        return None
    return r, msgs


@FUZZ
@given(cut=st.integers(0, len(ORIGINAL)))
def test_truncated_bag(tmp_path, cut):
    p = tmp_path / 't.mcap'
    p.write_bytes(ORIGINAL[:cut])
    out = _read_all(p)
    if out is not None:
        r, msgs = out
        full = 2400
        assert len(msgs) <= full
        if (
            cut < len(ORIGINAL) - 16
        ):  # summary cut off or data lost: said so, or all messages survived
            assert r.problems or len(msgs) == full
        for m in msgs:
            assert m.message is not None


@FUZZ
@given(pos=st.integers(0, len(ORIGINAL) - 1), data=st.binary(min_size=1, max_size=64))
def test_corrupted_bag(tmp_path, pos, data):
    b = bytearray(ORIGINAL)
    b[pos:pos + len(data)] = data
    p = tmp_path / 'c.mcap'
    p.write_bytes(bytes(b[: len(ORIGINAL)]))
    out = _read_all(p)
    if out is not None:
        r, msgs = out
        assert all(m.message is not None for m in msgs)


MCAP_MAGIC = b'\x89MCAP0\r\n'


@FUZZ
@given(data=st.binary(max_size=2048), with_magic=st.booleans())
def test_random_bytes_bag(tmp_path, data, with_magic):
    """Random bytes give no message and a reported problem naming the file.

    Random bytes (behind the MCAP magic or not) give no message and a reported problem
    naming the file; without the magic, the problem says so.
    """
    p = tmp_path / 'r.mcap'
    p.write_bytes((MCAP_MAGIC if with_magic else b'') + data)
    try:
        r = BagReader(p)
        msgs = list(r.messages(decode=True))
    except BagError as exc:
        assert str(p) in str(exc)
        return
    assert not msgs
    assert r.problems and all(str(p) in problem for problem in r.problems)
    if not with_magic and len(data) >= 8 and data[:8] != MCAP_MAGIC:
        assert any('InvalidMagic' in problem for problem in r.problems), r.problems


@FUZZ
@given(text=st.text(max_size=400))
def test_random_text_csv(tmp_path, text):
    p = tmp_path / 'r.csv'
    p.write_text(text, encoding='utf-8')
    for reader in (read_trajectory_csv, read_measurements_csv):
        try:
            reader(p)
        except DataError as exc:
            assert str(p) in str(exc)


@FUZZ
@given(
    rows=st.lists(
        st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(), st.floats()),
        max_size=20,
    )
)
def test_numeric_garbage_csv(tmp_path, rows):
    p = tmp_path / 'g.csv'
    p.write_text('time_s,depth_m,force_N\n' + ''.join(f'{a},{b},{c}\n' for a, b, c in rows))
    try:
        exps = read_measurements_csv(p)
    except DataError as exc:
        assert 'g.csv' in str(exc)
        return
    for e in exps:
        assert e.time_s.size >= 3 and all(e.time_s[1:] > e.time_s[:-1])


def test_binary_csv_is_a_clear_error(tmp_path):
    p = tmp_path / 'b.csv'
    p.write_bytes(b'\xff\xfe\x00garbage\x00')
    with pytest.raises(DataError, match='b.csv'):
        read_measurements_csv(p)
