"""CDR fields by hand: float seconds to a ROS stamp at its edges, and the reader and writer's alignment."""

import struct

import numpy as np
import pytest

from omnistair.io import livox
from omnistair.io.cdr import CdrReader, CdrWriter, seconds_to_stamp, stamp_to_seconds
from omnistair.io.messages import decode_odometry, encode_odometry


@pytest.mark.parametrize("t,stamp", [
  (1.9999999999, (2, 0)),  # rounds up to a whole second: the carry goes into sec
  (1.5, (1, 500_000_000)),
  (0.0, (0, 0)),
  (-0.0, (0, 0)),
  (2.0, (2, 0)),
  (1.0000000004, (1, 0)),  # rounds down
  (1.0000000006, (1, 1)),
  (1.9999999994, (1, 999_999_999)),  # the largest nanosec
  (-0.5, (-1, 500_000_000)),  # negative: sec = floor(t), nanosec still counts forward
  (-1e-10, (0, 0)),  # -0.1 ns rounds to 0: (-1, 1e9) carried
  (-2.25, (-3, 750_000_000)),
  (1_700_000_000.25, (1_700_000_000, 250_000_000)),
])
def test_seconds_to_stamp(t, stamp):
  assert seconds_to_stamp(t) == stamp
  assert 0 <= stamp[1] < 1_000_000_000


@pytest.mark.parametrize("t", [float("nan"), float("inf"), -float("inf"), 2.0 ** 31, -(2.0 ** 31) - 1.0])
def test_a_time_that_is_no_stamp_is_refused(t):
  with pytest.raises(ValueError, match="stamp"):
    seconds_to_stamp(t)


def test_nanosec_stays_below_a_second_everywhere():
  ts = np.random.default_rng(0).uniform(-5.0, 5.0, 2000)
  ts = np.concatenate([ts, np.round(ts) - 1e-10, np.round(ts) + 1e-10])
  for t in ts:
    sec, nsec = seconds_to_stamp(t)
    assert 0 <= nsec < 1_000_000_000 and abs(sec + nsec * 1e-9 - t) <= 0.5e-9 + 1e-15 * abs(t)


def test_the_writers_stamp_a_hair_below_a_second_as_the_next_second():
  raw = encode_odometry(1.9999999999, [0, 0, 0], [1, 0, 0, 0])
  assert struct.unpack_from("<iI", raw, 4) == (2, 0)
  assert decode_odometry(raw).t == 2.0
  c = livox.decode_cdr(livox.encode_cdr(1.9999999999, "mid360", np.zeros((2, 3), np.float32)))
  assert c.t == 2.0 and c.timebase == 2_000_000_000  # was 1.0 s: the nanoseconds wrapped without the carry
  assert stamp_to_seconds(7, 250_000_000) == 7.25


def test_the_reader_aligns_from_the_body_start_and_names_a_short_field():
  w = CdrWriter()
  w.u8(1)  # at 0
  w.u32(2)  # padded to 4
  w.u8(3)  # at 8
  w.f64(4.5)  # padded to 16
  w.string("ab")  # length 3 at 24, then 'ab\0' at 28
  raw = w.sample()
  assert raw[4:] == (b"\x01\x00\x00\x00" + struct.pack("<I", 2) + b"\x03" + b"\x00" * 7 + struct.pack("<d", 4.5)
                     + struct.pack("<I", 3) + b"ab\x00" + b"\x00")  # padded to 32 bytes as a DataWriter sends it
  assert len(w.sample(pad_to=1)) == 4 + 31
  r = CdrReader.of_sample(raw)
  assert (r.u8(), r.u32(), r.u8(), r.f64(), r.string()) == (1, 2, 3, (4.5,), "ab")
  with pytest.raises(ValueError, match="runs past the end"):
    r.u64()
  with pytest.raises(ValueError, match="little-endian"):
    CdrReader.of_sample(b"\x00\x00\x00\x00" + raw[4:])
  big = CdrReader.of_sample(b"\x00\x00\x00\x00" + struct.pack(">I", 9), big_endian=True)
  assert big.order == ">" and big.u32() == 9


def test_the_unaligned_reader_reads_packed_records():
  buf = b"\xff" + struct.pack("<HIQ", 7, 8, 9) + struct.pack("<I", 2) + b"hi"
  r = CdrReader(buf, 1, aligned=False)
  assert (r.u16(), r.u32(), r.u64(), bytes(r.sized())) == (7, 8, 9, b"hi") and r.pos == len(buf)
  with pytest.raises(ValueError, match="runs past the end"):
    CdrReader(buf, 1, 4, aligned=False).u32()
