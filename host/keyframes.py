"""The keyframe store: keyframes with Sim(3) poses and every frame's pose relative to one of them.

Shaped for a pose graph (facts 13), as LSD-SLAM's FramePoseStruct: a keyframe has a Sim(3) pose,
camera-to-world, that the graph may later move (:meth:`KeyframeStore.set_keyframe_pose`); a frame
stores only its pose *relative to its parent keyframe* (``pose_in_parent``: frame-to-parent, in
the parent's units), so moving a keyframe moves its frames. World poses and trajectories are
derived when asked for (:meth:`KeyframeStore.world_pose`, :meth:`KeyframeStore.trajectory`),
composed as ``parent.pose @ Sim3.from_se3(pose_in_parent)``; a frame that *is* its parent
keyframe (the keyframe's own frame) has ``pose_in_parent = None`` and the keyframe's pose.

A keyframe's data stays reachable by its id (relocalisation and loop closure track against old
keyframes): its grey image, its depth image where the sequence has one, the inverse depth and
variance (host arrays, NaN where there is no estimate) once known, and, while alive, its device
pyramid and tracking reference.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from . import constants as C
from .lie import SE3, Sim3


@dataclass(eq=False)
class Keyframe:
    """One keyframe: pose, data, and the counters the mapping and the keyframe policy use."""

    id: int
    frame_index: int                  #: the input frame it was made from
    timestamp: float
    pose: Sim3                        #: camera-to-world (scale: the keyframe's depth units)
    pyramid: Any = field(default=None, repr=False)     #: FramePyramid on the device, while alive
    image: np.ndarray | None = field(default=None, repr=False)      #: grey image (float32)
    depth_gt: np.ndarray | None = field(default=None, repr=False)   #: the sequence's depth (m)
    idepth: np.ndarray | None = field(default=None, repr=False)     #: inverse depth, NaN: none
    var: np.ndarray | None = field(default=None, repr=False)        #: its variance, NaN: none
    reference: Any = field(default=None, repr=False)   #: TrackingReference, while alive
    frames_tracked: int = 0           #: numFramesTrackedOnThis (good tracks)
    frames_attached: int = 0          #: frames tracked on it and not lost (good or not)
    frames_mapped: int = 0            #: numMappedOnThis
    frames_mapped_total: int = 0      #: numMappedOnThisTotal
    finished: bool = False            #: its depth is final (finalised, or never mapped)
    parent_id: int | None = None      #: the keyframe it was made from (tracking parent)

    @property
    def updates(self) -> int:
        """Mapping updates the keyframe received (numMappedOnThisTotal)."""
        return self.frames_mapped_total

    @property
    def keypoints(self) -> int:
        """Keypoints of its tracking reference at the finest tracking level (0 without one)."""
        return self.reference.level(C.SE3_TRACKING_MIN_LEVEL).n if self.reference is not None else 0

    def release_device(self) -> None:
        """Drop the device pyramid and tracking reference (the host data stays)."""
        self.pyramid = None
        self.reference = None


@dataclass(frozen=True)
class FramePose:
    """One input frame's place in the store (FramePoseStruct)."""

    index: int                        #: input frame index (increasing)
    timestamp: float
    parent_id: int                    #: the keyframe its pose is relative to
    pose_in_parent: SE3 | Sim3 | None  #: frame-to-parent; None: the parent keyframe's own pose
    lost: bool = False                #: tracking was lost (the last pose kept, or filled in)


class KeyframeStore:
    """Keyframes by id (0, 1, 2, ... in order of creation) and frames in input order."""

    def __init__(self) -> None:
        self._keyframes: dict[int, Keyframe] = {}
        self._frames: list[FramePose] = []

    # --- keyframes ------------------------------------------------------------------------------
    @property
    def next_id(self) -> int:
        """The id the next keyframe gets."""
        return len(self._keyframes)

    def add_keyframe(self, kf: Keyframe) -> Keyframe:
        if kf.id != self.next_id:
            raise ValueError(f"keyframe ids are consecutive: expected {self.next_id}, got {kf.id}")
        if not isinstance(kf.pose, Sim3):
            raise TypeError(f"keyframe {kf.id}: the pose must be a Sim3, not {type(kf.pose).__name__}")
        self._keyframes[kf.id] = kf
        return kf

    def keyframe(self, kf_id: int) -> Keyframe:
        try:
            return self._keyframes[kf_id]
        except KeyError:
            raise KeyError(f"no keyframe {kf_id} (the store holds {len(self)})") from None

    def keyframes(self) -> list[Keyframe]:
        """All keyframes in order of id."""
        return list(self._keyframes.values())

    @property
    def latest(self) -> Keyframe | None:
        return self._keyframes.get(self.next_id - 1)

    def set_keyframe_pose(self, kf_id: int, pose: Sim3) -> None:
        """Move a keyframe (e.g. after pose-graph optimisation); its frames move with it."""
        if not isinstance(pose, Sim3):
            raise TypeError(f"keyframe {kf_id}: the pose must be a Sim3, not {type(pose).__name__}")
        self.keyframe(kf_id).pose = pose

    def __len__(self) -> int:
        return len(self._keyframes)

    def __iter__(self) -> Iterator[Keyframe]:
        return iter(self.keyframes())

    # --- frames ---------------------------------------------------------------------------------
    def add_frame(self, index: int, timestamp: float, parent_id: int,
                  pose_in_parent: SE3 | Sim3 | None, lost: bool = False) -> FramePose:
        """Record frame ``index`` with its pose relative to keyframe ``parent_id``."""
        self.keyframe(parent_id)
        if self._frames and index <= self._frames[-1].index:
            raise ValueError(f"frame indices increase: frame {index} after frame {self._frames[-1].index}")
        if pose_in_parent is not None and not isinstance(pose_in_parent, (SE3, Sim3)):
            raise TypeError(f"frame {index}: pose_in_parent must be an SE3 or Sim3 or None")
        fp = FramePose(index, float(timestamp), parent_id, pose_in_parent, lost)
        self._frames.append(fp)
        return fp

    def set_frame_pose(self, index: int, parent_id: int, pose_in_parent: SE3 | Sim3) -> FramePose:
        """Re-express frame ``index`` relative to keyframe ``parent_id`` (its other fields kept),
        e.g. a lost frame's pose filled in once the poses around it are known."""
        self.keyframe(parent_id)
        if not isinstance(pose_in_parent, (SE3, Sim3)):
            raise TypeError(f"frame {index}: pose_in_parent must be an SE3 or Sim3")
        old = self.frame(index)
        k = next(k for k in range(len(self._frames) - 1, -1, -1) if self._frames[k] is old)
        self._frames[k] = FramePose(old.index, old.timestamp, parent_id, pose_in_parent, old.lost)
        return self._frames[k]

    @property
    def frames(self) -> list[FramePose]:
        return list(self._frames)

    @property
    def last_frame(self) -> FramePose | None:
        return self._frames[-1] if self._frames else None

    def frame(self, index: int) -> FramePose:
        """The frame with input index ``index``."""
        lo, hi = 0, len(self._frames)
        while lo < hi:  # indices increase: bisect
            mid = (lo + hi) // 2
            if self._frames[mid].index < index:
                lo = mid + 1
            else:
                hi = mid
        if lo == len(self._frames) or self._frames[lo].index != index:
            raise KeyError(f"no frame {index} in the store")
        return self._frames[lo]

    def world_pose(self, frame: FramePose | int) -> Sim3:
        """Camera-to-world of a frame (a FramePose or its input index), through its parent."""
        fp = frame if isinstance(frame, FramePose) else self.frame(frame)
        parent = self.keyframe(fp.parent_id).pose
        rel = fp.pose_in_parent
        if rel is None:
            return parent
        return parent @ (rel if isinstance(rel, Sim3) else Sim3.from_se3(rel))

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """``(stamps (N,), poses (N, 7))`` of every frame in input order, TUM
        ``tx ty tz qx qy qz qw`` camera-to-world (translation in the map's units)."""
        stamps = np.array([fp.timestamp for fp in self._frames], np.float64)
        poses = np.array([tum_row(self.world_pose(fp)) for fp in self._frames], np.float64).reshape(-1, 7)
        return stamps, poses


def tum_row(pose: Sim3) -> list[float]:
    """``tx ty tz qx qy qz qw`` of a Sim(3) pose (its scale is not part of a TUM line)."""
    return [*pose.t, *pose.to_se3().to_tum()[3:]]
