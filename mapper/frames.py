"""The stereo sensor-frame wire format, shared by camera drivers, ``asv sim`` and the mapper.

Consumes/produces: ``StereoFrame`` <-> bytes.  On a real vehicle a camera driver on the companion
publishes these; in simulation ``asv sim`` publishes the same bytes over zenoh on
``asv/<vehicle_id>/sensors/stereo``.  This module is the one definition of the format and of the
camera -> body -> local NED transform (``camera_to_ned``).

Binary layout (little-endian), version 1::

    offset  size  field
    0       4     magic  b"ASVS"
    4       2     uint16 version (= 1)
    6       2     uint16 reserved (0)
    8       4     uint32 header_len  H: bytes of the JSON header that follows
    12      H     UTF-8 JSON header (keys below)
    12+H    W*H*C left image, row-major, uint8
    ...     W*H*C right image, same size

JSON header keys: ``seq`` (int), ``timestamp_us`` (capture time on the vehicle's clock, the same clock
as MAVLink ``time_usec`` / ``time_boot_ms``), ``width``, ``height``, ``encoding`` ("mono8" | "bgr8"),
``calibration`` (see ``StereoCalibration``), ``pose`` (vehicle pose at capture: ``position_ned_m`` [3],
``q_body_to_ned_wxyz`` [4]), ``mount`` (camera on the body: ``t_body_m`` [3] position of the left
optical centre in body FRD, ``r_body_cam`` 3x3 rotation taking optical-frame vectors to body FRD).

Optical frame: x right, y down, z forward (OpenCV).  Body: FRD.  World: local NED.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field

import numpy as np

from asv_common.mathx import quat_to_rotmat

MAGIC = b"ASVS"
VERSION = 1
_PREFIX = struct.Struct("<4sHHI")
ENCODINGS = {"mono8": 1, "bgr8": 3}

# A forward-looking camera: optical z = body x (forward), optical x = body y (right), optical y = body z (down).
R_BODY_CAM_FORWARD = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


class FrameError(ValueError):
    """A frame that cannot be decoded or is inconsistent; the message says why."""


@dataclass(frozen=True, slots=True)
class StereoCalibration:
    """Pinhole calibration of the pair.

    When ``rectified`` is true the images are already row-aligned and only ``fx, fy, cx, cy`` and
    ``baseline_m`` are used (depth = fx * baseline_m / disparity).  Otherwise ``k_left``/``k_right``
    (3x3), ``d_left``/``d_right`` (OpenCV distortion, 5), and ``r``/``t_m`` (right camera pose relative to
    the left, OpenCV stereoCalibrate convention) describe the raw pair and the mapper rectifies it.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    rectified: bool = True
    doffs_px: float = 0.0
    k_left: tuple | None = None
    k_right: tuple | None = None
    d_left: tuple | None = None
    d_right: tuple | None = None
    r: tuple | None = None
    t_m: tuple | None = None

    def validate(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FrameError(f"calibration.{name} must be a finite number, got {v!r}")
        if self.fx <= 0 or self.fy <= 0 or self.baseline_m <= 0:
            raise FrameError("calibration fx, fy and baseline_m must be positive")
        if not self.rectified:
            for name in ("k_left", "k_right", "d_left", "d_right", "r", "t_m"):
                if getattr(self, name) is None:
                    raise FrameError(f"unrectified pair needs calibration.{name}")


@dataclass(frozen=True, slots=True)
class CameraMount:
    t_body_m: tuple[float, float, float] = (0.1, 0.0, 0.0)
    r_body_cam: tuple = R_BODY_CAM_FORWARD


@dataclass(frozen=True, slots=True)
class StereoFrame:
    seq: int
    timestamp_us: int
    width: int
    height: int
    encoding: str
    calibration: StereoCalibration
    position_ned_m: tuple[float, float, float]
    q_body_to_ned_wxyz: tuple[float, float, float, float]
    left: np.ndarray = field(repr=False)
    right: np.ndarray = field(repr=False)
    mount: CameraMount = CameraMount()

    def validate(self) -> None:
        """Raise ``FrameError`` if the frame is unusable (sizes, calibration, non-finite pose)."""
        if self.encoding not in ENCODINGS:
            raise FrameError(f"unknown encoding {self.encoding!r}")
        if self.width <= 0 or self.height <= 0:
            raise FrameError(f"bad image size {self.width}x{self.height}")
        shape = (self.height, self.width) if self.encoding == "mono8" else (self.height, self.width, 3)
        for eye, img in (("left", self.left), ("right", self.right)):
            if img.shape != shape or img.dtype != np.uint8:
                raise FrameError(f"{eye} image is {img.shape} {img.dtype}, header says {shape} uint8")
        self.calibration.validate()
        pose = list(self.position_ned_m) + list(self.q_body_to_ned_wxyz)
        if len(pose) != 7 or not all(math.isfinite(float(v)) for v in pose):
            raise FrameError(f"pose must be 7 finite numbers, got {pose}")
        qn = math.sqrt(sum(float(v) ** 2 for v in self.q_body_to_ned_wxyz))
        if abs(qn - 1.0) > 1e-3:
            raise FrameError(f"pose quaternion is not unit (norm {qn:.4f})")

    def encode(self) -> bytes:
        self.validate()
        cal = {k: getattr(self.calibration, k) for k in StereoCalibration.__slots__
               if getattr(self.calibration, k) is not None}
        header = {
            "seq": int(self.seq), "timestamp_us": int(self.timestamp_us),
            "width": self.width, "height": self.height, "encoding": self.encoding,
            "calibration": cal,
            "pose": {"position_ned_m": [float(v) for v in self.position_ned_m],
                     "q_body_to_ned_wxyz": [float(v) for v in self.q_body_to_ned_wxyz]},
            "mount": {"t_body_m": list(self.mount.t_body_m),
                      "r_body_cam": [list(r) for r in self.mount.r_body_cam]},
        }
        hb = json.dumps(header, separators=(",", ":")).encode()
        return b"".join([_PREFIX.pack(MAGIC, VERSION, 0, len(hb)), hb,
                         np.ascontiguousarray(self.left).tobytes(), np.ascontiguousarray(self.right).tobytes()])

    @staticmethod
    def decode(data: bytes | bytearray | memoryview) -> "StereoFrame":
        """Decode and validate; raises ``FrameError`` with the reason on anything malformed."""
        data = bytes(data)
        if len(data) < _PREFIX.size:
            raise FrameError(f"frame too short ({len(data)} bytes)")
        magic, version, _res, hlen = _PREFIX.unpack_from(data)
        if magic != MAGIC:
            raise FrameError(f"bad magic {magic!r}")
        if version != VERSION:
            raise FrameError(f"unsupported frame version {version}")
        if _PREFIX.size + hlen > len(data):
            raise FrameError("header length runs past the end of the frame")
        try:
            h = json.loads(data[_PREFIX.size:_PREFIX.size + hlen])
            w, hgt, enc = int(h["width"]), int(h["height"]), str(h["encoding"])
            ch = ENCODINGS[enc]
            cal_d = dict(h["calibration"])
            for k in ("k_left", "k_right", "d_left", "d_right", "r", "t_m"):
                if k in cal_d and cal_d[k] is not None:
                    cal_d[k] = _to_tuple(cal_d[k])
            cal = StereoCalibration(**cal_d)
            pose = h["pose"]
            mount_d = h.get("mount", {})
            mount = CameraMount(tuple(mount_d.get("t_body_m", CameraMount.t_body_m)),
                                _to_tuple(mount_d.get("r_body_cam", R_BODY_CAM_FORWARD)))
        except (KeyError, TypeError, ValueError) as exc:
            raise FrameError(f"bad frame header: {exc!r}") from None
        n = w * hgt * ch
        body = data[_PREFIX.size + hlen:]
        if w <= 0 or hgt <= 0 or len(body) != 2 * n:
            raise FrameError(f"image payload is {len(body)} bytes, header {w}x{hgt}x{ch} needs {2 * n}")
        shape = (hgt, w) if ch == 1 else (hgt, w, ch)
        left = np.frombuffer(body, np.uint8, n, 0).reshape(shape)
        right = np.frombuffer(body, np.uint8, n, n).reshape(shape)
        frame = StereoFrame(int(h["seq"]), int(h["timestamp_us"]), w, hgt, enc, cal,
                            tuple(float(v) for v in pose["position_ned_m"]),
                            tuple(float(v) for v in pose["q_body_to_ned_wxyz"]), left, right, mount)
        frame.validate()
        return frame


def _to_tuple(v):
    return tuple(_to_tuple(x) for x in v) if isinstance(v, (list, tuple)) else float(v)


def camera_to_ned(points_cam_m: np.ndarray, position_ned_m, q_body_to_ned_wxyz,
                  mount: CameraMount = CameraMount()) -> np.ndarray:
    """The one camera -> body -> local NED transform: (N, 3) optical-frame points -> (N, 3) NED."""
    r_bc = np.asarray(mount.r_body_cam, dtype=float)
    p_body = np.asarray(points_cam_m, dtype=float).reshape(-1, 3) @ r_bc.T + np.asarray(mount.t_body_m)
    r_nb = quat_to_rotmat(q_body_to_ned_wxyz)
    return p_body @ r_nb.T + np.asarray(position_ned_m, dtype=float)


def camera_pose_ned(position_ned_m, q_body_to_ned_wxyz, mount: CameraMount = CameraMount()
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(origin_ned_m, R_ned_cam) of the left optical frame: for renderers and ray casting."""
    r_nb = quat_to_rotmat(q_body_to_ned_wxyz)
    origin = r_nb @ np.asarray(mount.t_body_m) + np.asarray(position_ned_m, dtype=float)
    return origin, r_nb @ np.asarray(mount.r_body_cam, dtype=float)
