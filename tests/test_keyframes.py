"""The keyframe store (lsdflow.keyframes): Sim(3) keyframe poses, frames relative to a parent.

Host-only (no device): moving a keyframe moves exactly its frames; world poses are composed as
``parent.pose @ Sim3.from_se3(pose_in_parent)`` (bit for bit: the trajectory files depend on
it); trajectories come in input order; lost frames keep the pose they were given; keyframes and
their data are found by id; misuse is refused.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.keyframes import Keyframe, KeyframeStore, tum_row
from lsdflow.lie import SE3, Sim3

RNG = np.random.default_rng(7)


def _sim3(rng=RNG, scale: float = 1.0) -> Sim3:
    T = SE3.random(rng, trans_scale=0.5)
    return Sim3.from_se3(T, scale)


def _store() -> tuple[KeyframeStore, list[SE3]]:
    """Two keyframes; frames 0-3 on keyframe 0 (0 is its own frame), 4-6 on keyframe 1
    (4 is its own frame)."""
    store = KeyframeStore()
    store.add_keyframe(Keyframe(0, 0, 0.0, Sim3()))
    store.add_keyframe(Keyframe(1, 4, 0.4, _sim3(scale=1.7),
                                idepth=np.full((2, 3), 0.5, np.float32)))
    rels = [SE3.random(RNG, trans_scale=0.1) for _ in range(7)]
    for i in range(7):
        parent = 0 if i < 4 else 1
        own = i in (0, 4)
        store.add_frame(i, 0.1 * i, parent, None if own else rels[i])
    return store, rels


def _same(a: Sim3, b: Sim3) -> bool:
    return (np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t) and a.s == b.s)


def test_world_pose_is_the_parent_pose_composed_with_the_relative_pose_bit_for_bit():
    store, rels = _store()
    kf1 = store.keyframe(1)
    for i in (5, 6):
        assert _same(store.world_pose(i), kf1.pose @ Sim3.from_se3(rels[i]))
    assert store.world_pose(4) is kf1.pose, "a keyframe's own frame has the keyframe's pose"
    # Sim(3) semantics: the relative translation is in the parent's units (scaled by its scale)
    rel = SE3(np.eye(3), [1.0, 0.0, 0.0])
    store.add_frame(7, 0.7, 1, rel)
    expected = 1.7 * (kf1.pose.R @ [1.0, 0.0, 0.0]) + kf1.pose.t
    assert np.allclose(store.world_pose(7).t, expected, atol=1e-12)


def test_moving_a_keyframe_moves_its_frames_and_only_those():
    store, _ = _store()
    stamps, before = store.trajectory()
    shift = Sim3(np.eye(3), [0.25, -0.5, 1.0])
    store.set_keyframe_pose(1, shift @ store.keyframe(1).pose)
    _, after = store.trajectory()
    assert np.array_equal(after[:4], before[:4]), "frames of keyframe 0 did not move"
    assert np.allclose(after[4:, :3], before[4:, :3] + [0.25, -0.5, 1.0], atol=1e-12)
    assert np.allclose(np.abs(after[4:, 3:]), np.abs(before[4:, 3:]), atol=1e-12), "no rotation"
    # a rotation of keyframe 1 about its own centre turns its frames around it
    R = SE3.exp([0, 0, 0, 0, 0, 0.3]).R
    c = store.keyframe(1).pose
    store.set_keyframe_pose(1, Sim3(c.R @ R, c.t, c.s))
    for i in (5, 6):
        moved = store.world_pose(i)
        assert not np.allclose(moved.t, after[i, :3])
        assert np.isclose(np.linalg.norm(moved.t - c.t), np.linalg.norm(after[i, :3] - c.t))


def test_trajectory_is_every_frame_in_input_order_as_tum_rows():
    store, _ = _store()
    stamps, poses = store.trajectory()
    assert poses.shape == (7, 7) and np.array_equal(stamps, 0.1 * np.arange(7))
    for i, fp in enumerate(store.frames):
        assert fp.index == i
        assert poses[i].tolist() == tum_row(store.world_pose(fp))
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0)
    with pytest.raises(ValueError, match="frame 3 after frame 6"):
        store.add_frame(3, 0.3, 0, None)
    with pytest.raises(ValueError):
        store.add_frame(6, 0.6, 0, None)


def test_a_lost_frame_keeps_the_pose_it_was_given_and_moves_with_its_parent():
    store, _ = _store()
    last = store.last_frame
    lost = store.add_frame(7, 0.7, last.parent_id, last.pose_in_parent, lost=True)
    assert lost.lost and not last.lost
    assert _same(store.world_pose(7), store.world_pose(6))
    store.set_keyframe_pose(1, Sim3(np.eye(3), [1.0, 2.0, 3.0]))
    assert _same(store.world_pose(7), store.world_pose(6)), "still the last frame's pose"
    assert [f.lost for f in store.frames] == [False] * 7 + [True]


def test_keyframes_and_their_data_by_id():
    store, _ = _store()
    assert len(store) == 2 and store.next_id == 2 and store.latest is store.keyframe(1)
    kf = store.keyframe(1)
    assert kf.frame_index == 4 and kf.idepth.shape == (2, 3) and kf.keypoints == 0
    assert [k.id for k in store] == [0, 1]
    assert store.frame(5).parent_id == 1
    with pytest.raises(KeyError, match="no keyframe 5"):
        store.keyframe(5)
    with pytest.raises(KeyError, match="no frame 9"):
        store.frame(9)
    with pytest.raises(KeyError, match="no keyframe 3"):
        store.add_frame(8, 0.8, 3, None)


def test_misuse_is_refused():
    store, _ = _store()
    with pytest.raises(ValueError, match="expected 2, got 4"):
        store.add_keyframe(Keyframe(4, 9, 0.9, Sim3()))
    with pytest.raises(TypeError, match="Sim3"):
        store.add_keyframe(Keyframe(2, 9, 0.9, SE3()))
    with pytest.raises(TypeError, match="Sim3"):
        store.set_keyframe_pose(0, SE3())
    with pytest.raises(TypeError, match="pose_in_parent"):
        store.add_frame(8, 0.8, 0, np.eye(4))
    kf = store.keyframe(1)
    kf.pyramid, kf.reference = object(), None
    kf.release_device()
    assert kf.pyramid is None and kf.idepth is not None, "host data stays"
