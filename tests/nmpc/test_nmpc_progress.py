"""No-progress detection on a stepped clock: a jam is reported, a slow approach is not."""

from __future__ import annotations

import numpy as np

from cnmpc_node.progress import ProgressMonitor

GOALS = np.array([[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]])


def _at(distance_0: float, distance_1: float) -> np.ndarray:
    return GOALS - np.array([[distance_0, 0.0, 0.0], [distance_1, 0.0, 0.0]])


def test_an_agent_held_away_from_its_goal_is_reported_after_the_window() -> None:
    monitor = ProgressMonitor(window=5.0)
    for k in range(40):  # agent 0 arrives, agent 1 stays 1.5 m short (the jam of the notes)
        now = 0.1 * k
        snapshot = monitor.update(now, _at(max(2.0 - 0.1 * k, 0.0), 1.5), GOALS)
    assert not snapshot.stalled  # agent 0 kept the sum shrinking until 2 s
    for k in range(40, 90):
        snapshot = monitor.update(0.1 * k, _at(0.0, 1.5), GOALS)
    assert snapshot.stalled and snapshot.stalls == 1
    assert snapshot.no_progress_seconds >= 5.0 and snapshot.remaining_m == 1.3


def test_a_slow_steady_approach_and_an_arrived_swarm_are_not_stalled() -> None:
    monitor = ProgressMonitor(window=5.0)
    for k in range(300):  # 3 cm/s: each step is tiny, the window sees 0.15 m
        snapshot = monitor.update(0.1 * k, _at(10.0 - 0.003 * k, 0.0), GOALS)
        assert not snapshot.stalled
    for k in range(300, 500):
        snapshot = monitor.update(0.1 * k, _at(0.1, 0.05), GOALS)
    assert not snapshot.stalled and snapshot.no_progress_seconds == 0.0


def test_new_references_restart_the_window_and_moving_again_ends_the_stall() -> None:
    monitor = ProgressMonitor(window=5.0)
    for k in range(60):
        snapshot = monitor.update(0.1 * k, _at(1.5, 0.0), GOALS)
    assert snapshot.stalled
    moved_goals = GOALS + np.array([[0.0, 3.0, 0.0], [0.0, 0.0, 0.0]])
    snapshot = monitor.update(6.1, _at(1.5, 0.0), moved_goals)
    assert not snapshot.stalled and snapshot.no_progress_seconds == 0.0
    for k in range(62, 130):
        snapshot = monitor.update(0.1 * k, _at(1.5, 0.0), moved_goals)
    assert snapshot.stalled and snapshot.stalls == 2
    snapshot = monitor.update(
        13.1, moved_goals - np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]), moved_goals
    )
    assert not snapshot.stalled


def test_a_stalled_crowd_is_sent_to_alternating_heights_and_given_back_its_goals() -> None:
    from cnmpc_node.progress import UNJAM_HEIGHT, UNJAM_HOLD, ProgressSnapshot, Unjammer

    refs = np.zeros((3, 8))
    refs[:, :3] = [[0.0, 0.0, 1.5], [2.0, 0.0, 1.5], [4.0, 0.0, 1.5]]
    positions = refs[:, :3] + np.array([[1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0]])  # 2 away
    unjammer = Unjammer()
    moving = ProgressSnapshot(False, 0.2, 0, 2.0)
    assert np.array_equal(unjammer.references(0.0, refs, positions, moving), refs)
    stuck = ProgressSnapshot(False, 1.5, 0, 2.0)
    layered = unjammer.references(1.0, refs, positions, stuck)
    assert list(layered[:, 2]) == [1.5 + UNJAM_HEIGHT, 1.5 - UNJAM_HEIGHT, 1.5]  # arrived: kept
    assert np.array_equal(layered[:, :2], refs[:, :2]) and unjammer.active
    assert unjammer.references(1.0 + UNJAM_HOLD - 0.1, refs, positions, moving)[0, 2] > 1.5
    assert np.array_equal(
        unjammer.references(1.0 + UNJAM_HOLD + 0.1, refs, positions, moving), refs
    )
    assert not unjammer.active


def test_an_agent_its_layer_holds_away_gets_its_goal_back_and_the_layers_wait_for_progress() -> (
    None
):
    """Agent 1 waited on the ground (not flown yet), so the controller saw no progress and
    layered it at 1 m - UNJAM_HEIGHT; once it sits there, the layers give its goal back and
    do not come back until progress resumed (they held it below its goal for good)."""
    from cnmpc_node.progress import UNJAM_HEIGHT, ProgressSnapshot, Unjammer

    refs = np.zeros((2, 8))
    refs[:, :3] = [[3.0, 0.0, 1.0], [4.5, 0.0, 1.0]]
    stuck = ProgressSnapshot(False, 3.0, 0, 0.25)
    unjammer = Unjammer()
    on_ground = np.array([[3.0, 0.0, 1.0], [4.5, 0.0, 0.0]])
    assert unjammer.references(1.0, refs, on_ground, stuck)[1, 2] == 1.0 - UNJAM_HEIGHT
    on_layer = np.array([[3.0, 0.0, 1.0], [4.5, 0.0, 1.0 - UNJAM_HEIGHT]])
    assert np.array_equal(unjammer.references(2.0, refs, on_layer, stuck), refs)
    assert not unjammer.active
    assert np.array_equal(unjammer.references(2.1, refs, on_layer, stuck), refs), "spent"
    moving = ProgressSnapshot(False, 0.1, 0, 0.1)
    assert np.array_equal(unjammer.references(2.5, refs, on_layer, moving), refs)
    assert unjammer.references(4.0, refs, on_ground, stuck)[1, 2] < 1.0, "armed again"
