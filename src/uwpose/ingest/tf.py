"""A minimal tf tree: static and time-varying transforms, and chains between frames.

A chain from ``parent`` to ``child`` may cross static edges (/tf_static) and dynamic
edges (/tf) in either direction. Dynamic edges are sampled at the stamps of the
densest one; the others are interpolated there (linear position, SLERP), and stamps
outside any edge's time range are dropped.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from uwpose.errors import RecordingError
from uwpose.geometry import Pose, interpolate_poses, quat_from_rotation, rotation_from_quat
from uwpose.ingest.model import PoseTrack

Edge = tuple[str, str]


class TfBuffer:
    def __init__(self) -> None:
        self.static: dict[Edge, Pose] = {}
        self._dynamic: dict[Edge, tuple[list[int], list[list[float]]]] = {}

    def add(self, msg: Any, static: bool) -> None:
        """Add a tf2_msgs/TFMessage (ROS quaternions are x, y, z, w)."""
        for tf in msg.transforms:
            edge = (tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/"))
            t, r = tf.transform.translation, tf.transform.rotation
            values = [t.x, t.y, t.z, r.w, r.x, r.y, r.z]
            if static:
                self.static[edge] = Pose(values[:3], values[3:])
            else:
                stamp = tf.header.stamp.sec * 1_000_000_000 + tf.header.stamp.nanosec
                stamps, rows = self._dynamic.setdefault(edge, ([], []))
                stamps.append(stamp)
                rows.append(values)

    def frames(self) -> list[str]:
        names = {f for edge in [*self.static, *self._dynamic] for f in edge}
        return sorted(names)

    def _path(self, parent: str, child: str, where: str) -> list[tuple[Edge, bool]]:
        """Edges from parent to child, each with True when traversed child -> parent."""
        graph: dict[str, list[tuple[str, Edge, bool]]] = {}
        for edge in [*self.static, *self._dynamic]:
            graph.setdefault(edge[0], []).append((edge[1], edge, False))
            graph.setdefault(edge[1], []).append((edge[0], edge, True))
        previous: dict[str, tuple[str, Edge, bool] | None] = {parent: None}
        queue = deque([parent])
        while queue:
            frame = queue.popleft()
            for nxt, edge, inverted in graph.get(frame, []):
                if nxt not in previous:
                    previous[nxt] = (frame, edge, inverted)
                    queue.append(nxt)
        if child not in previous or parent not in graph:
            raise RecordingError(
                f"{where}: no tf chain from {parent!r} to {child!r}; frames in the tf tree: "
                f"{self.frames()}"
            )
        path = []
        frame = child
        while previous[frame] is not None:
            frame, edge, inverted = previous[frame]  # type: ignore[misc]
            path.append((edge, inverted))
        return path[::-1]

    def static_pose(self, parent: str, child: str, where: str) -> Pose:
        pose = Pose.identity()
        for edge, inverted in self._path(parent, child, where):
            if edge not in self.static:
                raise RecordingError(
                    f"{where}: tf {edge[0]} -> {edge[1]} is not static (/tf_static)"
                )
            step = self.static[edge]
            pose = pose * (step.inverse() if inverted else step)
        return pose

    def _edge_track(self, edge: Edge, where: str) -> PoseTrack:
        stamps, rows = self._dynamic[edge]
        order = np.argsort(np.asarray(stamps), kind="stable")
        data = np.asarray(rows, dtype=np.float64)[order]
        return PoseTrack.build(
            np.asarray(stamps)[order],
            data[:, :3],
            data[:, 3:],
            f"{where}: tf {edge[0]} -> {edge[1]}",
        )

    def track(self, parent: str, child: str, where: str) -> PoseTrack:
        """T_parent_child over time along the chain."""
        path = self._path(parent, child, where)
        tracks = {e: self._edge_track(e, where) for e, _ in path if e not in self.static}
        if not tracks:
            raise RecordingError(
                f"{where}: the tf chain {parent!r} -> {child!r} holds no /tf transform"
            )
        ref = max(tracks.values(), key=len).stamps_ns
        lo = max(t.stamps_ns[0] for t in tracks.values())
        hi = min(t.stamps_ns[-1] for t in tracks.values())
        ref = ref[(ref >= lo) & (ref <= hi)]
        if not len(ref):
            raise RecordingError(
                f"{where}: the /tf transforms of the chain {parent!r} -> {child!r} "
                "do not overlap in time"
            )
        positions = np.zeros((len(ref), 3))
        rotation = rotation_from_quat(np.tile([1.0, 0, 0, 0], (len(ref), 1)))
        for edge, inverted in path:
            p, r = self._edge_at(edge, tracks, ref)
            if inverted:
                r = r.inv()
                p = -r.apply(p)
            positions = positions + rotation.apply(p)
            rotation = rotation * r
        return PoseTrack(ref, positions, quat_from_rotation(rotation), parent, child)

    def _edge_at(self, edge: Edge, tracks: dict[Edge, PoseTrack], ref: np.ndarray) -> tuple:
        if edge in self.static:
            pose = self.static[edge]
            return np.tile(pose.position, (len(ref), 1)), rotation_from_quat(
                np.tile(pose.quaternion, (len(ref), 1))
            )
        t = tracks[edge]
        t0 = t.stamps_ns[0]
        if len(t) == 1:
            return np.tile(t.positions[0], (len(ref), 1)), rotation_from_quat(
                np.tile(t.quaternions[0], (len(ref), 1))
            )
        p, q = interpolate_poses(
            (t.stamps_ns - t0) * 1e-9, t.positions, t.quaternions, (ref - t0) * 1e-9
        )
        return p, rotation_from_quat(q)
