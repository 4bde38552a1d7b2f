import numpy as np
import pytest

from asv_common.mathx import quat_from_euler
from mapper.frames import FrameError, StereoCalibration, StereoFrame, camera_to_ned


def _frame(**kw):
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (48, 64), dtype=np.uint8)
    args = dict(seq=7, timestamp_us=123456, width=64, height=48, encoding="mono8",
                calibration=StereoCalibration(fx=50.0, fy=50.0, cx=32.0, cy=24.0, baseline_m=0.12),
                position_ned_m=(1.0, 2.0, -3.0), q_body_to_ned_wxyz=quat_from_euler(0, 0, 0.3),
                left=left, right=np.roll(left, 2, axis=1))
    args.update(kw)
    return StereoFrame(**args)


def test_round_trip_keeps_every_field():
    f = _frame()
    g = StereoFrame.decode(f.encode())
    assert (g.seq, g.timestamp_us, g.width, g.height) == (7, 123456, 64, 48)
    assert g.calibration == f.calibration
    assert np.array_equal(g.left, f.left) and np.array_equal(g.right, f.right)
    assert np.allclose(g.q_body_to_ned_wxyz, f.q_body_to_ned_wxyz)


@pytest.mark.parametrize("mutate", [
    lambda b: b[:10], lambda b: b"XXXX" + b[4:], lambda b: b[:-1], lambda b: b[:12] + b"X" + b[13:],
])
def test_malformed_bytes_raise_frame_error(mutate):
    with pytest.raises(FrameError):
        StereoFrame.decode(mutate(_frame().encode()))


def test_nan_pose_and_bad_calibration_rejected():
    with pytest.raises(FrameError):
        _frame(position_ned_m=(float("nan"), 0.0, 0.0)).encode()
    with pytest.raises(FrameError):
        _frame(calibration=StereoCalibration(fx=-1.0, fy=50.0, cx=32.0, cy=24.0, baseline_m=0.12)).encode()


def test_camera_to_ned_forward_camera_with_yaw():
    # a point 2 m straight ahead of the camera, vehicle yawed 90 deg (facing east), camera 0.1 m forward
    p = camera_to_ned(np.array([[0.0, 0.0, 2.0]]), (0.0, 0.0, -1.0), quat_from_euler(0, 0, np.pi / 2))
    assert np.allclose(p, [[0.0, 2.1, -1.0]], atol=1e-9)
