"""Match image stamps to a pose track and pair stereo images (pure numpy).

Images are matched on header stamps either to the nearest pose within a tolerance,
or by interpolating between the two neighbouring poses (linear position, SLERP
rotation, via ``uwpose.geometry.interpolate_poses``). Frames outside the pose time
range, across a pose gap, or without a pose within tolerance are dropped, and the
reason of each drop is returned so the summary can count them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwpose.errors import ConfigError
from uwpose.geometry import interpolate_poses
from uwpose.ingest.model import PoseTrack

OUTSIDE_RANGE = "outside_pose_range"
POSE_GAP = "pose_gap"
NO_POSE = "no_pose_within_tolerance"
NO_PAIR = "no_stereo_pair"


@dataclass
class SyncResult:
    """Per image: pose (valid rows only meaningful), keep mask, drop reason ('' = kept)."""

    positions: np.ndarray
    quaternions: np.ndarray
    keep: np.ndarray
    reasons: np.ndarray
    offsets_s: np.ndarray  # image stamp - nearest pose stamp, every image
    method: str


def median_period_s(stamps_ns: np.ndarray) -> float:
    steps = np.diff(stamps_ns)
    return float(np.median(steps)) * 1e-9 if steps.size else float("inf")


def nearest_index(stamps_ns: np.ndarray, query_ns: np.ndarray) -> np.ndarray:
    """Index of the nearest stamp (sorted ``stamps_ns``) for each query."""
    right = np.clip(np.searchsorted(stamps_ns, query_ns), 1, len(stamps_ns) - 1)
    left = right - 1
    if len(stamps_ns) == 1:
        return np.zeros(len(query_ns), dtype=np.int64)
    closer_left = np.abs(query_ns - stamps_ns[left]) <= np.abs(stamps_ns[right] - query_ns)
    return np.where(closer_left, left, right)


def choose_method(method: str, image_stamps_ns: np.ndarray, track: PoseTrack) -> str:
    if method != "auto":
        return method
    # Interpolation needs poses at least as fast as images (5% slack for jitter).
    fast = median_period_s(track.stamps_ns) <= 1.05 * median_period_s(image_stamps_ns)
    return "interpolate" if fast and len(track) > 1 else "nearest"


def synchronise(
    image_stamps_ns: np.ndarray,
    track: PoseTrack,
    method: str = "auto",
    tolerance_s: float = 0.02,
    max_gap_s: float | None = None,
) -> SyncResult:
    query = np.asarray(image_stamps_ns, dtype=np.int64)
    method = choose_method(method, query, track)
    nearest = nearest_index(track.stamps_ns, query)
    offsets = (query - track.stamps_ns[nearest]) * 1e-9
    if method == "nearest":
        return _nearest(track, nearest, offsets, tolerance_s)
    if method == "interpolate":
        if len(track) < 2:
            raise ConfigError("sync.method interpolate needs at least two poses; use nearest")
        return _interpolate(query, track, offsets, max_gap_s)
    raise ConfigError(f"sync.method: expected auto, interpolate or nearest, got {method!r}")


def _nearest(track: PoseTrack, nearest: np.ndarray, offsets: np.ndarray, tol: float) -> SyncResult:
    keep = np.abs(offsets) <= tol
    reasons = np.where(keep, "", NO_POSE).astype(object)
    return SyncResult(
        track.positions[nearest], track.quaternions[nearest], keep, reasons, offsets, "nearest"
    )


def _interpolate(
    query: np.ndarray, track: PoseTrack, offsets: np.ndarray, max_gap_s: float | None
) -> SyncResult:
    stamps = track.stamps_ns
    n = len(query)
    reasons = np.full(n, "", dtype=object)
    inside = (query >= stamps[0]) & (query <= stamps[-1])
    reasons[~inside] = OUTSIDE_RANGE
    if max_gap_s is None:
        max_gap_s = 2.5 * median_period_s(stamps)
    # Interval [stamps[k], stamps[k+1]] holding each query; a query on the last stamp uses
    # the last interval.
    k = np.clip(np.searchsorted(stamps, query, side="right") - 1, 0, max(len(stamps) - 2, 0))
    if len(stamps) > 1:
        gap = (stamps[k + 1] - stamps[k]) * 1e-9
        across = inside & (gap > max_gap_s)
        reasons[across] = POSE_GAP
    keep = reasons == ""
    positions = np.zeros((n, 3))
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    if np.any(keep):
        # Relative seconds keep full float precision for epoch-sized stamps.
        t0 = stamps[0]
        positions[keep], quats[keep] = interpolate_poses(
            (stamps - t0) * 1e-9, track.positions, track.quaternions, (query[keep] - t0) * 1e-9
        )
    return SyncResult(positions, quats, keep, reasons, offsets, "interpolate")


def pair_stereo(
    left_ns: np.ndarray,
    right_ns: np.ndarray,
    pairing: str = "exact",
    tolerance_s: float | None = None,
) -> np.ndarray:
    """Index of the right image paired with each left image, -1 where none.

    ``exact``: identical stamps. ``nearest``: the closest right image within the tolerance
    (default half the median left frame period), each right image used at most once.
    """
    left_ns = np.asarray(left_ns, dtype=np.int64)
    right_ns = np.asarray(right_ns, dtype=np.int64)
    pairs = np.full(len(left_ns), -1, dtype=np.int64)
    if not len(right_ns) or not len(left_ns):
        return pairs
    if pairing == "exact":
        pos = np.clip(np.searchsorted(right_ns, left_ns), 0, len(right_ns) - 1)
        hit = right_ns[pos] == left_ns
        pairs[hit] = pos[hit]
        return pairs
    if pairing != "nearest":
        raise ConfigError(f"stereo.pairing: expected exact or nearest, got {pairing!r}")
    if tolerance_s is None:
        tolerance_s = 0.5 * median_period_s(left_ns)
    nearest = nearest_index(right_ns, left_ns)
    dist = np.abs(right_ns[nearest] - left_ns)
    ok = dist <= tolerance_s * 1e9
    # One right image per left image: where two left images claim it, the closer wins.
    order = np.lexsort((dist, nearest))
    first = np.ones(len(order), dtype=bool)
    first[1:] = nearest[order][1:] != nearest[order][:-1]
    winner = np.zeros(len(left_ns), dtype=bool)
    winner[order[first]] = True
    ok &= winner
    pairs[ok] = nearest[ok]
    return pairs
