"""Foxglove messages of the companion's state: the pure core of the live view and the MCAP recording.

What it is for: everything a robotics user looks at in Foxglove (a 3D scene with the vehicle, the map, the
planned path, the reference the autopilot is given and the flown track; camera images; plots) built as
Foxglove's well-known schemas (``foxglove.messages``: FrameTransforms, PoseInFrame, SceneUpdate,
CompressedImage, CameraCalibration, Log), so Foxglove's panels show them without set-up.  No sockets, no
clocks: callers pass the time stamp (``t_ns``) and the data; ``companion/foxglove_view.py`` is the shell that
logs these on channels, and ``asv log convert`` (``asv/logs.py``) uses the same builders for converted logs.

Frames (one tree, ``/tf``):

    world        ENU, z up: the display frame (Foxglove's 3D panel draws its z axis up)
    local_ned    the companion's local NED (metres), child of ``world`` by a fixed rotation (``Q_WORLD_NED``):
                 every point stays in NED; the conversion to ENU is this one transform at the visualiser's edge
    body_frd     the vehicle (FRD), child of ``local_ned``: position and the attitude quaternion (body -> NED)
    camera_optical  the left camera's optical frame (x right, y down, z forward), child of ``body_frd``, from the
                 stereo frames' mount (``mapper.frames.CameraMount``)

The occupancy map goes out as changed regions: the map's cells are grouped in cubic blocks of
``block_cells``; a change re-sends only the blocks it touched, each as one SceneEntity (``map/i_j_k``) whose
cubes are the block's occupied cells on the surface of the occupied volume (an occupied cell with a free or
unknown face neighbour; the inside of a solid object cannot be seen anyway), coloured by height; a block left
with no such cell is deleted.  The ground layer (cells within one cell of z = 0) is left out: the 3D panel
draws its own grid.  Thousands of cubes per update are encoded with numpy into the SceneUpdate protobuf (a
template record from the SDK's own encoder, positions and colours written in place), not one Python object
per cube: 0.1 ms per thousand cubes where the SDK's objects take 5 ms.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

FRAME_WORLD = "world"
FRAME_NED = "local_ned"
FRAME_BODY = "body_frd"
FRAME_CAMERA = "camera_optical"

#: rotation of local NED within the ENU world frame (x, y, z, w): 180 deg about (1, 1, 0)/sqrt(2), i.e. the
#: matrix [[0, 1, 0], [1, 0, 0], [0, 0, -1]] taking NED vectors to ENU
Q_WORLD_NED = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)


def timestamp(t_ns: int) -> Timestamp:
    t_ns = max(0, int(t_ns))
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _quat(q_wxyz) -> Quaternion:
    w, x, y, z = (float(v) for v in q_wxyz)
    return Quaternion(x=x, y=y, z=z, w=w)


def _vec(p) -> Vector3:
    return Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def rotmat_to_quat_wxyz(r) -> tuple[float, float, float, float]:
    """A rotation matrix (3x3, proper) as a unit quaternion (w, x, y, z), w >= 0."""
    m = np.asarray(r, dtype=float).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(v * v for v in q))
    q = tuple(v / n for v in q)
    return q if q[0] >= 0 else tuple(-v for v in q)


# ---------------------------------------------------------------------------------------------- frames


def world_transform(t_ns: int) -> FrameTransform:
    """``world`` (ENU) -> ``local_ned``: the fixed rotation at the visualiser's edge."""
    x, y, z, w = Q_WORLD_NED
    return FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=FRAME_WORLD, child_frame_id=FRAME_NED,
                          translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=Quaternion(x=x, y=y, z=z, w=w))


def body_transform(t_ns: int, position_ned_m, q_body_to_ned_wxyz) -> FrameTransform:
    return FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=FRAME_NED, child_frame_id=FRAME_BODY,
                          translation=_vec(position_ned_m), rotation=_quat(q_body_to_ned_wxyz))


def camera_transform(t_ns: int, t_body_m, r_body_cam) -> FrameTransform:
    return FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=FRAME_BODY, child_frame_id=FRAME_CAMERA,
                          translation=_vec(t_body_m), rotation=_quat(rotmat_to_quat_wxyz(r_body_cam)))


def transforms(items: list[FrameTransform]) -> FrameTransforms:
    return FrameTransforms(transforms=list(items))


def vehicle_pose(t_ns: int, position_ned_m, q_body_to_ned_wxyz) -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(t_ns), frame_id=FRAME_NED,
                       pose=Pose(position=_vec(position_ned_m), orientation=_quat(q_body_to_ned_wxyz)))


# ---------------------------------------------------------------------------------------------- lines


def rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=float(r), g=float(g), b=float(b), a=float(a))


PLANNED_COLOR = (0.12, 0.47, 0.71, 0.9)      # blue, as in the report's plots
REFERENCE_COLOR = (1.0, 0.6, 0.0, 1.0)       # orange: the setpoints the autopilot was given
TRACK_COLOR = (0.84, 0.15, 0.16, 1.0)        # red: flown


def line_entity(t_ns: int, entity_id: str, points_ned_m, color=PLANNED_COLOR, *, thickness_px: float = 3.0,
                label: str = "") -> SceneEntity:
    """A line strip through ``points_ned_m`` (N, 3) in ``local_ned``, drawn ``thickness_px`` wide at any zoom."""
    pts = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
    texts = []
    if label and len(pts):
        texts = [TextPrimitive(pose=Pose(position=_vec(pts[-1]), orientation=Quaternion(w=1.0)),
                               billboard=True, font_size=12.0, scale_invariant=True, color=rgba(*color),
                               text=label)]
    return SceneEntity(timestamp=timestamp(t_ns), frame_id=FRAME_NED, id=entity_id,
                       lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip,
                                            pose=Pose(orientation=Quaternion(w=1.0)),
                                            thickness=float(thickness_px), scale_invariant=True,
                                            points=[Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in pts],
                                            color=rgba(*color))],
                       texts=texts)


def scene(entities: list[SceneEntity] = (), deletions: tuple[str, ...] = (), t_ns: int = 0) -> SceneUpdate:
    return SceneUpdate(entities=list(entities),
                       deletions=[SceneEntityDeletion(timestamp=timestamp(t_ns), id=i) for i in deletions])


class TrackChunks:
    """The flown track as line entities of at most ``chunk`` points (``track/0``, ``track/1``, ...): an update
    re-sends only the newest chunk, so a long flight does not re-send its whole track every time."""

    def __init__(self, chunk: int = 100, min_step_m: float = 0.05):
        if chunk < 2:
            raise ValueError(f"chunk must be at least 2 points, got {chunk}")
        self.chunk = int(chunk)
        self.min_step_m = float(min_step_m)
        self._done = 0                          # chunks completed
        self._pts: list[tuple[float, float, float]] = []
        self.dirty = False

    def add(self, position_ned_m) -> None:
        p = tuple(float(v) for v in position_ned_m)
        if not all(math.isfinite(v) for v in p):
            return
        if self._pts and math.dist(self._pts[-1], p) < self.min_step_m:
            return
        if len(self._pts) >= self.chunk:        # start the next chunk where this one ends (no gap)
            self._done += 1
            self._pts = [self._pts[-1]]
        self._pts.append(p)
        self.dirty = True

    def current(self, t_ns: int) -> SceneEntity | None:
        """The chunk being drawn (None before two points), and the update is no longer pending."""
        self.dirty = False
        if len(self._pts) < 2:
            return None
        return line_entity(t_ns, f"track/{self._done}", self._pts, TRACK_COLOR, thickness_px=2.5)


# ---------------------------------------------------------------------------------------------- the world


def world_entities(t_ns: int, world) -> list[SceneEntity]:
    """The world's objects (``asv_common.world``) as translucent shapes: grey for the prior map's, hatched
    objects (``known: false``) in outline only would need lines; they are drawn fainter instead."""
    out = []
    for o in world.objects:
        c = o.center_ned_m
        col = rgba(0.6, 0.6, 0.6, 0.35 if o.known else 0.12)
        if o.type == "box":
            half = 0.5 * float(o.yaw_rad)
            q = Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))    # yaw about NED down
            prim = {"cubes": [CubePrimitive(pose=Pose(position=_vec(c), orientation=q),
                                            size=_vec(o.size_m), color=col)]}
        elif o.type == "cylinder":
            d = 2.0 * float(o.radius_m)
            prim = {"cylinders": [CylinderPrimitive(pose=Pose(position=_vec(c), orientation=Quaternion(w=1.0)),
                                                    size=Vector3(x=d, y=d, z=float(o.height_m)),
                                                    bottom_scale=1.0, top_scale=1.0, color=col)]}
        else:
            continue
        out.append(SceneEntity(timestamp=timestamp(t_ns), frame_id=FRAME_NED, id=f"world/{o.name}", **prim,
                               texts=[TextPrimitive(pose=Pose(position=_vec(c), orientation=Quaternion(w=1.0)),
                                                    billboard=True, font_size=12.0, scale_invariant=True,
                                                    color=rgba(0.2, 0.2, 0.2, 1.0), text=o.name)]))
    return out


# ---------------------------------------------------------------------------------------------- the map


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


_SENTINELS = (1.2345678901234567e-7, 2.3456789012345678e-7, 3.4567890123456789e-7,
              4.5678901234567891e-7, 5.6789012345678912e-7, 6.7890123456789123e-7)


@dataclass(frozen=True, slots=True)
class _CubeTemplate:
    record: bytes            # one ``cubes`` field of a SceneEntity: tag, length, CubePrimitive
    dtype: np.dtype          # x, y, z, r, g, b at their byte offsets inside ``record``


def _cube_template(size_m: float) -> _CubeTemplate:
    sx, sy, sz, sr, sg, sb = _SENTINELS
    cube = CubePrimitive(pose=Pose(position=Vector3(x=sx, y=sy, z=sz), orientation=Quaternion(w=1.0)),
                         size=Vector3(x=size_m, y=size_m, z=size_m), color=Color(r=sr, g=sg, b=sb, a=1.0))
    rec = SceneEntity(cubes=[cube]).encode()          # an entity with only this field encodes to the field
    offsets = []
    for s in _SENTINELS:
        pat = struct.pack("<d", s)
        at = rec.find(pat)
        if at < 0 or rec.find(pat, at + 1) >= 0:
            raise RuntimeError("foxglove SDK encodes CubePrimitive differently than expected")
        offsets.append(at)
    dt = np.dtype({"names": ["x", "y", "z", "r", "g", "b"], "formats": ["<f8"] * 6, "offsets": offsets,
                   "itemsize": len(rec)})
    return _CubeTemplate(rec, dt)


def _entity_prefix() -> bytes:
    """The tag of SceneUpdate.entities (field bytes before the entity's length)."""
    inner = SceneEntity(id="a").encode()
    outer = SceneUpdate(entities=[SceneEntity(id="a")]).encode()
    assert outer.endswith(inner)
    head = outer[: len(outer) - len(inner)]
    return head[:-1]                                  # the length (1 byte here) is written per entity


def height_colors(down_m: np.ndarray, top_m: float = 10.0) -> np.ndarray:
    """(N, 3) RGB by height above ground (0 .. ``top_m`` m): dark blue -> teal -> yellow (viridis-like)."""
    stops = np.array([[0.27, 0.00, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38],
                      [0.99, 0.91, 0.14]])
    h = np.clip(-np.asarray(down_m, dtype=float) / top_m, 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(h.astype(int), len(stops) - 2)
    f = (h - i)[:, None]
    return stops[i] * (1 - f) + stops[i + 1] * f


class MapBlocks:
    """SceneUpdates of an ``OccupancyMap`` (``mapper.occupancy``): whole, or the blocks a change touched.

    ``update(box_min_ned_m, box_max_ned_m, t_ns)`` -> (SceneUpdate bytes, blocks sent, cubes sent) for every
    block overlapping the box whose surface cells changed since they were last sent; ``full(t_ns)`` for every
    block that holds an occupied cell (and deletions of blocks sent before that no longer hold any), for a
    viewer that joins late and for seeking in a recording.  Reads the map through its public copy
    (``logodds_array``, taken under the map's lock) and its ``occupied_q`` threshold: safe from a worker
    thread.
    """

    def __init__(self, occupancy, *, block_cells: int = 20, top_m: float = 10.0, skip_ground: bool = True):
        if block_cells < 2:
            raise ValueError(f"block_cells must be at least 2, got {block_cells}")
        self.map = occupancy
        self.b = int(block_cells)
        self.res = float(occupancy.resolution_m)
        self.bmin = np.asarray(occupancy.bounds_min_ned_m, dtype=float)
        self.shape = np.asarray(occupancy.shape, dtype=int)
        self.nblocks = -(-self.shape // self.b)
        self.top_m = float(top_m)
        self.skip_ground = bool(skip_ground)
        self.occ_q = int(occupancy.config.occupied_q)      # a cell is occupied when its log-odds exceed this
        self._tpl = _cube_template(self.res)
        self._prefix = _entity_prefix()
        self.sent: set[tuple[int, int, int]] = set()     # blocks that hold cubes in the viewer's scene
        self._digest: dict[tuple[int, int, int], int] = {}  # block -> hash of its surface cells, as last sent
        self.cubes_sent = 0

    def _blocks_in(self, lo_ned_m, hi_ned_m) -> list[tuple[int, int, int]]:
        lo = np.floor((np.asarray(lo_ned_m, dtype=float) - self.bmin) / self.res).astype(int) // self.b
        hi = np.floor((np.asarray(hi_ned_m, dtype=float) - self.bmin) / self.res - 1e-9).astype(int) // self.b
        lo = np.clip(lo, 0, self.nblocks - 1)
        hi = np.clip(hi, 0, self.nblocks - 1)
        return [(i, j, k) for i in range(lo[0], hi[0] + 1) for j in range(lo[1], hi[1] + 1)
                for k in range(lo[2], hi[2] + 1)]

    def _occupied_region(self, blocks: list[tuple[int, int, int]]) -> tuple[np.ndarray, np.ndarray]:
        """Occupied cells (bool) over the blocks' bounding box grown by one cell, and its first cell's index.
        Cells past the map's edge are not occupied."""
        bl = np.asarray(blocks, dtype=int).reshape(-1, 3)
        c_lo = bl.min(axis=0) * self.b - 1
        c_hi = (bl.max(axis=0) + 1) * self.b + 1
        grid = self.map.logodds_array()                   # a copy, taken under the map's lock
        s_lo = np.maximum(c_lo, 0)
        s_hi = np.minimum(c_hi, self.shape)
        region = np.zeros(tuple(c_hi - c_lo), dtype=bool)
        dst = tuple(slice(a - o, b - o) for a, b, o in zip(s_lo, s_hi, c_lo))
        region[dst] = grid[tuple(slice(a, b) for a, b in zip(s_lo, s_hi))] > self.occ_q
        return region, c_lo

    def _surface_cells(self, region: np.ndarray, origin: np.ndarray, blk) -> np.ndarray:
        """Cell indices (K, 3) of block ``blk`` that are occupied with a non-occupied face neighbour."""
        c0 = np.asarray(blk) * self.b
        o = c0 - origin                                    # >= 1: the region has a one-cell margin
        occ = region[o[0] - 1:o[0] + self.b + 1, o[1] - 1:o[1] + self.b + 1, o[2] - 1:o[2] + self.b + 1]
        core = occ[1:-1, 1:-1, 1:-1]
        inner = (occ[:-2, 1:-1, 1:-1] & occ[2:, 1:-1, 1:-1] & occ[1:-1, :-2, 1:-1] & occ[1:-1, 2:, 1:-1]
                 & occ[1:-1, 1:-1, :-2] & occ[1:-1, 1:-1, 2:])
        return np.argwhere(core & ~inner) + c0

    def _entity(self, blk: tuple[int, int, int], cells: np.ndarray, t_ns: int) -> tuple[bytes, int]:
        centres = self.bmin + (cells + 0.5) * self.res
        if self.skip_ground:
            centres = centres[centres[:, 2] < -self.res]
        if not len(centres):
            return b"", 0
        head = SceneEntity(timestamp=timestamp(t_ns), frame_id=FRAME_NED, id=f"map/{blk[0]}_{blk[1]}_{blk[2]}",
                           frame_locked=True).encode()
        arr = np.zeros(len(centres), dtype=self._tpl.dtype)
        raw = arr.view(np.uint8).reshape(len(centres), -1)
        raw[:] = np.frombuffer(self._tpl.record, np.uint8)
        arr["x"], arr["y"], arr["z"] = centres[:, 0], centres[:, 1], centres[:, 2]
        col = height_colors(centres[:, 2], self.top_m)
        arr["r"], arr["g"], arr["b"] = col[:, 0], col[:, 1], col[:, 2]
        self.cubes_sent += len(centres)
        return head + arr.tobytes(), len(centres)

    def _encode(self, blocks: list[tuple[int, int, int]], t_ns: int, *, resend: bool = False
                ) -> tuple[bytes, int, int]:
        parts: list[bytes] = []
        deletions: list[str] = []
        n_cubes = 0
        if not blocks:
            return b"", 0, 0
        region, origin = self._occupied_region(blocks)
        for blk in blocks:
            cells = self._surface_cells(region, origin, blk)
            digest = hash(cells.tobytes())
            if not resend and self._digest.get(blk) == digest:
                continue                 # free space carved around it, its surface unchanged: nothing to send
            self._digest[blk] = digest
            body, n = self._entity(blk, cells, t_ns)
            if body:
                parts.append(self._prefix + _varint(len(body)) + body)
                n_cubes += n
                self.sent.add(blk)
            elif blk in self.sent:
                deletions.append(f"map/{blk[0]}_{blk[1]}_{blk[2]}")
                self.sent.discard(blk)
        dele = scene(deletions=tuple(deletions), t_ns=t_ns).encode() if deletions else b""
        return dele + b"".join(parts), len(parts) + len(deletions), n_cubes

    def update(self, box_min_ned_m, box_max_ned_m, t_ns: int) -> tuple[bytes, int, int]:
        return self._encode(self._blocks_in(box_min_ned_m, box_max_ned_m), t_ns)

    def full(self, t_ns: int) -> tuple[bytes, int, int]:
        occ = self.map.logodds_array() > self.occ_q
        if self.skip_ground:                               # cells whose centre is within one cell of z = 0
            k_ground = int(np.floor((-self.res - self.bmin[2]) / self.res))
            occ[:, :, max(0, k_ground):] = False
        nb = self.nblocks
        pad = [(0, int(nb[a] * self.b - occ.shape[a])) for a in range(3)]
        occ = np.pad(occ, pad)
        any_ = occ.reshape(nb[0], self.b, nb[1], self.b, nb[2], self.b).any(axis=(1, 3, 5))
        occupied = {tuple(int(v) for v in ijk) for ijk in np.argwhere(any_)}
        return self._encode(sorted(occupied | self.sent), t_ns, resend=True)


# ---------------------------------------------------------------------------------------------- images and logs


def jpeg_image(t_ns: int, image: np.ndarray, quality: int = 80, frame_id: str = FRAME_CAMERA) -> CompressedImage:
    """A mono8 or bgr8 image as a JPEG CompressedImage (OpenCV's encoder)."""
    import cv2
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return CompressedImage(timestamp=timestamp(t_ns), frame_id=frame_id, data=buf.tobytes(), format="jpeg")


def camera_calibration(t_ns: int, calibration, width: int, height: int,
                       frame_id: str = FRAME_CAMERA) -> CameraCalibration:
    """A rectified pinhole camera (``mapper.frames.StereoCalibration``) as Foxglove's CameraCalibration."""
    fx, fy, cx, cy = (float(calibration.fx), float(calibration.fy), float(calibration.cx), float(calibration.cy))
    return CameraCalibration(timestamp=timestamp(t_ns), frame_id=frame_id, width=int(width), height=int(height),
                             distortion_model="plumb_bob", D=[0.0] * 5,
                             K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                             R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                             P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])


WARNING_KINDS = frozenset(("link_lost", "deadman", "signature_rejected", "speed_mismatch", "plan_failed",
                           "monitor_brake", "monitor_escape", "mission_failing", "speed_mismatch"))
ERROR_KINDS = frozenset(("component_failed", "mission_failed", "action_failed", "task_failed"))


def log_message(t_ns: int, kind: str, source: str, text: str) -> Log:
    level = LogLevel.Error if kind in ERROR_KINDS else LogLevel.Warning if kind in WARNING_KINDS else LogLevel.Info
    return Log(timestamp=timestamp(t_ns), level=level, message=text, name=source or "companion")


def event_text(d: dict, limit: int = 300) -> str:
    """One line for a Log panel: the kind, then the detail's fields."""
    rest = ", ".join(f"{k}={v}" for k, v in d.items() if k not in ("kind", "time_s", "t_s", "source", "wall_time"))
    text = f"{d.get('kind', '?')}" + (f": {rest}" if rest else "")
    return text if len(text) <= limit else text[:limit] + "..."


# ---------------------------------------------------------------------------------------------- JSON schemas


def json_schema(title: str, properties: dict | None = None) -> dict:
    """A JSON schema for a JSON channel (Foxglove's Plot and Raw Message panels read the field names)."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
            "properties": dict(properties or {})}


NUM = {"type": ["number", "null"]}
STR = {"type": ["string", "null"]}

SCHEMAS = {
    "/vehicle/battery": json_schema("asv.Battery", {"time_s": NUM, "voltage_v": NUM, "current_a": NUM,
                                                    "remaining": NUM}),
    "/vehicle/link": json_schema("asv.Link", {"time_s": NUM, "ok": {"type": "boolean"}, "heartbeat_age_s": NUM,
                                              "loss_fraction": NUM, "offboard": STR}),
    "/vehicle/state": json_schema("asv.VehicleState", {"time_s": NUM, "north_m": NUM, "east_m": NUM, "down_m": NUM,
                                                       "height_m": NUM, "speed_m_s": NUM, "yaw_rad": NUM,
                                                       "mode": STR, "armed": {"type": "boolean"}}),
    "/control": json_schema("asv.Control", {"time_s": NUM, "profile": STR, "e_max_m": NUM, "primitive": STR,
                                            "tracking_error_m": NUM}),
    "/events": json_schema("asv.Event", {"time_s": NUM, "kind": STR, "source": STR}),
    "/executive/events": json_schema("asv.ExecutiveEvent", {"kind": STR, "source": STR}),
    "/executive/intentions": json_schema("asv.Intentions", {"mission": STR, "mission_status": STR,
                                                            "goals": {"type": "array"}}),
    "/monitor/decisions": json_schema("asv.MonitorDecision", {"reason": STR, "action": STR}),
    "/planner/calls": json_schema("asv.PlannerCall", {"label": STR, "status": STR, "elapsed_s": NUM,
                                                      "waypoints": NUM}),
    "/map/summary": json_schema("asv.MapSummary", {"version": NUM, "occupied": NUM, "blocks": NUM, "cubes": NUM}),
}


__all__ = ["FRAME_BODY", "FRAME_CAMERA", "FRAME_NED", "FRAME_WORLD", "MapBlocks", "Q_WORLD_NED", "SCHEMAS",
           "TrackChunks", "body_transform", "camera_calibration", "camera_transform", "event_text",
           "height_colors", "jpeg_image", "json_schema", "line_entity", "log_message", "rotmat_to_quat_wxyz",
           "scene", "timestamp", "transforms", "vehicle_pose", "world_entities", "world_transform"]
