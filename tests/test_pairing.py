"""Depth/skeleton pairing: same seq first, else nearest stamp within tolerance."""

from teleopd.pairing import Pairer


def frame(seq, stamp_ns):
    return {"seq": seq, "stamp_ns": stamp_ns}


def test_same_seq_wins_over_nearer_stamp():
    p = Pairer(tolerance_ns=20_000_000)
    a, b = frame(1, 100_000_000), frame(2, 133_000_000)
    p.add_depth(a)
    p.add_depth(b)
    assert p.match(frame(1, 133_000_000)) is a


def test_nearest_stamp_within_tolerance_when_seq_differs():
    p = Pairer(tolerance_ns=20_000_000)
    a, b = frame(10, 100_000_000), frame(11, 133_000_000)
    p.add_depth(a)
    p.add_depth(b)
    assert p.match(frame(99, 128_000_000)) is b
    assert p.match(frame(99, 170_000_000)) is None  # 37 ms from the nearest: flows alone


def test_repeated_seq_pairs_with_newest():
    p = Pairer(tolerance_ns=0)
    old, new = frame(5, 1), frame(5, 2)
    p.add_depth(old)
    p.add_depth(new)
    assert p.match(frame(5, 2)) is new


def test_evicted_unpaired_depth_is_counted():
    p = Pairer(tolerance_ns=0, keep=2)
    for seq in range(5):
        p.add_depth(frame(seq, seq))
    assert p.unpaired_depth == 3


def test_own_depth_may_still_arrive_until_a_newer_one_is_here():
    p = Pairer(tolerance_ns=20_000_000)
    p.add_depth(frame(4, 100))
    skel = frame(5, 100)  # a stuck clock: the previous depth frame has the same stamp
    assert p.match(skel, same_seq_only=True) is None and p.may_still_arrive(skel)
    assert p.match(skel)["seq"] == 4  # the fallback, used only once waiting is over
    p.add_depth(frame(6, 133))
    assert not p.may_still_arrive(skel)
