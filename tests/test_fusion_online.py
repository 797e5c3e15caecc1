"""uwpose.fusion.OnlineFusion: readings fed one at a time in arrival order give the batch
pass's fused poses frame for frame, each as soon as the filter has what it needs; late
readings are skipped and counted; bad readings name the stream and field."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_truth import EXTRINSICS, Helix, Noise, Recording, record
from test_fusion import settings, with_outliers
from uwpose.errors import RecordingError
from uwpose.fusion import FusionResult, OnlineFusion, fuse

HELIX = Helix()
POSE_LATENCY = 0.037  # s: inference delay; the poses arrive this late


def arrivals(rec: Recording, latency: float = POSE_LATENCY) -> list[tuple[float, str, int]]:
    """(arrival time, stream, row): IMU, depth and DVL on time, poses ``latency`` late."""
    events = [(float(t), "imu", i) for i, t in enumerate(rec.imu.t)]
    events += [(float(t), "depth", i) for i, t in enumerate(rec.depth.t)]
    events += [(float(t), "dvl", i) for i, t in enumerate(rec.dvl.t)]
    events += [(float(t) + latency, "pose", i) for i, t in enumerate(rec.poses.t)]
    return sorted(events)


def feed(online: OnlineFusion, rec: Recording, stream: str, i: int) -> list:
    if stream == "imu":
        return online.add_imu(rec.imu.t[i], rec.imu.gyro[i], rec.imu.accel[i])
    if stream == "depth":
        return online.add_depth(rec.depth.t[i], rec.depth.z[i], rec.depth.std[i])
    if stream == "dvl":
        return online.add_dvl(rec.dvl.t[i], rec.dvl.velocity[i], rec.dvl.std[i])
    cov = rec.poses.covariance[i]
    return online.add_pose(rec.poses.t[i], rec.poses.position[i], rec.poses.quaternion[i], cov)


def run_online(rec: Recording, cfg, latency: float = POSE_LATENCY):
    """Feed ``rec`` in arrival order: the frames with the arrival time each came out at,
    and the pass's result."""
    online, out = OnlineFusion(cfg, EXTRINSICS), []
    for arrival, stream, i in arrivals(rec, latency):
        out += [(arrival, frame) for frame in feed(online, rec, stream, i)]
    out += [(np.inf, frame) for frame in online.finish()]
    return out, online.result()


def batch(rec: Recording, cfg) -> FusionResult:
    return fuse(rec.imu, rec.poses, cfg, EXTRINSICS, depth=rec.depth, dvl=rec.dvl)


def assert_same(out: list, online: FusionResult, reference: FusionResult) -> None:
    frames = [frame for _, frame in out]
    np.testing.assert_array_equal([f.row for f in frames], reference.frame_index)
    np.testing.assert_array_equal([f.accepted for f in frames], reference.accepted)
    np.testing.assert_array_equal([f.forced for f in frames], reference.forced)
    ref = reference.filtered
    np.testing.assert_allclose([f.position for f in frames], ref.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose([f.quaternion for f in frames], ref.quaternion, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        [f.covariance for f in frames], ref.covariance, rtol=1e-9, atol=1e-18
    )
    np.testing.assert_allclose(online.filtered.position, ref.position, rtol=0, atol=1e-12)
    assert online.counts == reference.counts


def test_fed_reading_by_reading_it_gives_the_batch_pass_frame_for_frame() -> None:
    rec = record(HELIX, 12.0, Noise(seed=31))
    cfg = settings()
    out, online = run_online(rec, cfg)
    assert_same(out, online, batch(rec, cfg))
    # each frame comes out once its pose and the next IMU sample are in: within one
    # IMU period of the pose's arrival, never before; the first start_check + 1 wait
    # for the start's verdict, which comes with the pose start_check frames later
    period = float(np.diff(rec.imu.t).max())
    lags = np.array([arrival - frame.t for arrival, frame in out])
    k = cfg.pose.start_check
    frame_period = float(np.diff(rec.poses.t).max())
    assert lags.min() >= POSE_LATENCY - 1e-12
    assert lags[k + 1 :].max() <= POSE_LATENCY + period + 1e-9
    assert lags[: k + 1].max() <= k * frame_period + POSE_LATENCY + period + 1e-9
    assert len(out) == len(rec.poses.t)


def test_a_gross_first_pose_waits_for_the_start_check_and_matches_the_batch_start() -> None:
    clean = record(HELIX, 8.0, Noise(seed=32))
    dirty = with_outliers(clean, np.array([0, 1]), seed=3)  # the first two poses 1 m off
    cfg = settings()
    reference = batch(dirty, cfg)
    assert reference.frame_index[0] == 2  # the batch start check skipped them
    out, online = run_online(dirty, cfg)
    assert_same(out, online, reference)
    assert online.counts["pose"].skipped == 2


def test_without_the_start_check_and_with_a_longer_latency_it_still_matches() -> None:
    rec = record(HELIX, 6.0, Noise(seed=33), imu_rate=100.0)
    cfg = settings("pose.start_check=0")
    out, online = run_online(rec, cfg, latency=0.25)  # 2.5 frames behind
    assert_same(out, online, batch(rec, cfg))


def test_a_reading_behind_the_filter_is_skipped_and_counted() -> None:
    rec = record(HELIX, 4.0, Noise(seed=34))
    late = 12  # the DVL goes quiet from its 13th reading; that one turns up at the end

    def skipped(with_late: bool) -> int:
        online = OnlineFusion(settings(), EXTRINSICS)
        for _, stream, i in arrivals(rec):
            if not (stream == "dvl" and i >= late):
                feed(online, rec, stream, i)
        if with_late:
            assert online.add_dvl(rec.dvl.t[late], rec.dvl.velocity[late]) == []
        online.finish()
        return online.result().counts["dvl"].skipped

    assert skipped(True) == skipped(False) + 1


def test_bad_readings_name_the_stream_and_field() -> None:
    online = OnlineFusion(settings(), EXTRINSICS)
    online.add_imu(0.0, np.zeros(3), [0.0, 0.0, 9.81])
    with pytest.raises(RecordingError, match=r"imu\.t: stamps must increase strictly; row 1"):
        online.add_imu(0.0, np.zeros(3), [0.0, 0.0, 9.81])
    with pytest.raises(RecordingError, match=r"imu reading 1 at 0\.010000 s: imu\.gyro"):
        online.add_imu(0.01, [np.nan, 0.0, 0.0], [0.0, 0.0, 9.81])
    with pytest.raises(RecordingError, match=r"pose\.quaternion"):
        online.add_pose(0.02, np.zeros(3), [2.0, 0.0, 0.0, 0.0])
    with pytest.raises(RecordingError, match=r"pose\.t: no pose at or after the first IMU"):
        online.finish()  # none to start from
    with pytest.raises(RecordingError, match="after finish"):
        online.add_depth(0.03, 1.0)


def test_with_no_start_confirmable_it_starts_at_the_first_pose_as_the_batch_pass() -> None:
    rec = record(HELIX, 0.4, Noise(seed=35))  # 4 poses: none has 5 after it to confirm it
    cfg = settings("pose.start_check=5")
    reference = batch(rec, cfg)
    assert reference.frame_index[0] == 0
    out, online = run_online(rec, cfg)
    assert all(arrival == np.inf for arrival, _ in out)  # nothing before finish()
    assert_same(out, online, reference)
