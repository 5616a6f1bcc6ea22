"""The plausibility rules of position reads (hardware.readings), without a bus."""

import numpy as np

from hardware.readings import PositionReads

V = np.array([1.5, 1.5])


def test_a_read_far_from_the_goal_is_not_used_and_the_next_one_is():
    reads = PositionReads(np.array([0.5, -0.2]), tolerance=0.35, agreement=0.05, velocity=V, confirm=False)
    reads.add(np.array([2.5, -0.2]), 0.0)  # joint 0: a 2 rad glitch
    assert not reads.done and np.isnan(reads.value[0]) and reads.value[1] == -0.2
    reads.add(np.array([0.45, -0.21]), 0.001)
    assert reads.done
    np.testing.assert_array_equal(reads.value, [0.45, -0.21])


def test_without_a_goal_two_reads_must_agree_allowing_for_motion_at_the_speed_limit():
    reads = PositionReads(None, tolerance=0.35, agreement=0.01, velocity=V, confirm=False)
    reads.add(np.array([0.0, 1.0]), 0.0)
    assert not reads.done  # one read is never enough without a goal
    reads.add(np.array([0.14, 1.0]), 0.1)  # joint 0 moved 0.14 rad in 0.1 s: within 0.01 + 1.5 * 0.1
    assert reads.done
    reads = PositionReads(None, tolerance=0.35, agreement=0.01, velocity=V, confirm=False)
    reads.add(np.array([0.0, 1.0]), 0.0)
    reads.add(np.array([0.3, 1.0]), 0.1)  # faster than the joint can move
    assert not reads.done and reads.value[1] == 1.0


def test_verdict_tells_a_joint_that_is_elsewhere_from_one_whose_reads_disagree():
    reads = PositionReads(np.array([0.0, 0.0]), tolerance=0.35, agreement=0.01, velocity=V, confirm=True)
    for k, q in enumerate(([0.8, 1.2], [0.8, -0.9], [0.8, 0.7], [0.8, np.nan])):
        reads.add(np.array(q), 0.001 * k)
    assert not reads.done
    verdict = reads.verdict()
    assert verdict.elsewhere == [0] and verdict.implausible == [1] and verdict.position[0] == 0.8
    assert reads.history(1)[:3] == [1.2, -0.9, 0.7]


def test_confirm_needs_two_plausible_reads_in_a_row():
    reads = PositionReads(np.array([0.0]), tolerance=0.35, agreement=0.01, velocity=V[:1], confirm=True)
    reads.add(np.array([0.9]), 0.0)  # implausible
    reads.add(np.array([0.0]), 0.0)  # plausible, but the read before it was not
    assert not reads.done
    reads.add(np.array([0.001]), 0.0)
    assert reads.done and reads.value[0] == 0.001
