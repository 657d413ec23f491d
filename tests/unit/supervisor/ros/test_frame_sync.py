"""Colour/depth pairing: matches within the slop, drops and counts the rest, never pairs across the slop."""
from supervisor.ros.frame_sync import FrameSync


def test_pairs_within_slop_in_either_order():
    s = FrameSync(slop_s=0.01)
    assert s.push_color(1.000, "c1") is None
    p = s.push_depth(1.005, "d1")
    assert (p.stamp_s, p.color, p.depth) == (1.000, "c1", "d1")
    assert s.push_depth(2.000, "d2") is None
    p = s.push_color(2.008, "c2")
    assert (p.stamp_s, p.color, p.depth) == (2.008, "c2", "d2")
    assert s.dropped == 0


def test_never_pairs_beyond_slop_and_counts_what_it_drops():
    s = FrameSync(slop_s=0.01, queue_size=3)
    for i in range(5):
        assert s.push_color(float(i), f"c{i}") is None  # depth stream missing
    assert s.dropped == 2  # queue of 3 overflowed twice
    p = s.push_depth(4.002, "d4")
    assert p.color == "c4"
    assert s.dropped == 4  # c2 and c3 can never pair now


def test_picks_the_closest_candidate():
    s = FrameSync(slop_s=0.05)
    s.push_depth(1.00, "a")
    s.push_depth(1.03, "b")
    p = s.push_color(1.035, "c")
    assert p.depth == "b"
