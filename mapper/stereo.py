"""Stereo front end of the mapper: a stereo pair -> disparity -> depth -> points in local NED.

For: turning ``mapper.frames.StereoFrame`` (from ``asv sim`` over zenoh, or a real camera driver) into
the 3D points and sensor origin the occupancy map integrates (issue 4; the seed's "3D grid map
continuously updated from stereo").

Consumes: a ``StereoFrame`` (mono8 or bgr8 pair, ``StereoCalibration``, pose at capture, mount), or two
images.  Produces: disparity (px, NaN = no estimate), depth (m), ``DepthImage`` (depth on the match
grid with its intrinsics) and ``points_from_frame`` -> ``(points_ned_m (N, 3), origin_ned_m (3,))``,
the camera -> body -> NED step done by ``mapper.frames.camera_to_ned`` (the one place for it).

Method: OpenCV semi-global matching (Hirschmuller 2008, ``StereoSGBM``; ``MODE_SGBM_3WAY`` by default,
the fastest mode) or block matching (``StereoBM``), with a uniqueness test, the left-right consistency
check (``disp12MaxDiff``), the speckle filter and a texture mask against stereo noise; on a resampled
grid (by default full columns, half rows) for speed, disparity reported in input pixels.
Unrectified pairs are rectified
with ``cv2.stereoRectify`` / ``initUndistortRectifyMap`` (maps cached per calibration and size) and
their points rotated back into the original left optical frame.  Depth = fx * B / (d + doffs)
(Middlebury convention; doffs = 0 for rectified pairs with a shared principal point).  After range
limits and subsampling, an optional open3d statistical or radius outlier removal.

Pure and synchronous; no clock; the only state is the matcher objects and the rectification cache.
Note: OpenCV's thread count is process-global; this module does not change it.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from mapper.frames import FrameError, StereoCalibration, StereoFrame, camera_pose_ned, camera_to_ned

METHODS = ("sgbm3way", "sgbm", "bm")
OUTLIER_FILTERS = ("none", "statistical", "radius")


@dataclass(frozen=True, slots=True)
class StereoConfig:
    """Stereo matching and point extraction.  Defaults chosen by measurement (docs/sensors.md).

    method: "sgbm3way" (default, fastest SGM), "sgbm" (5-path SGM) or "bm" (block matching).
    scale: match at this fraction of the input columns (0.25..1).  scale_rows: the fraction for the
    rows (None = ``scale``).  The default, full columns and half rows, keeps full disparity resolution
    at half the cost of full resolution: in the sim's plant flight it raised map precision (occupied
    cells within a voxel of the geometry) from 0.77 (half resolution) to 0.93.
    num_disparities_px: disparity search range in *input* pixels (rounded up to a multiple of 16 at
    the match scale); sets the nearest measurable depth, fx * B / num_disparities_px.
    min_disparity_px: first disparity searched (input px).  block_size_px: matching window (odd, at
    the match scale, 3..21).  p1_per_px, p2_per_px: SGM smoothness penalties for disparity changes of
    1 px and of more, per pixel of the window (P = value * block_size_px**2, P2 > P1; smaller than
    OpenCV's usual 8 / 32: follows slanted surfaces better, and is better on Middlebury too).
    uniqueness_pct: best cost must beat the second best by this (0..100).
    speckle_window_px: blobs of disparity smaller than this (px at match scale) are removed; 0 = off.
    600 (not OpenCV's usual 100) removes most of the random matches of a surface nearer than the
    search range allows, at no cost on Middlebury or the sim views.  speckle_range_px: disparity
    variation allowed inside a blob.  lr_max_diff_px: left-right check tolerance (px at match scale);
    negative = off.
    min_texture: pixels whose 7x7 neighbourhood (match scale) has a grey-level standard deviation
    below this get no disparity (SGM otherwise spreads disparities into sky and blank walls: phantom
    obstacles); 0 = off.
    pad_left: pad both images on the left by the search range before matching, so the left
    ``num_disparities`` columns (which OpenCV leaves without disparity) are matched too wherever their
    match lies inside the right image (+5 % density on Middlebury at the same bad-pixel rate, but in
    the sim 1-15 % of those columns' points are > 0.5 m off against 0.2-3 % elsewhere: off by default).
    subpixel_refine: re-estimate the sub-pixel part of every disparity by a parabola through the
    zero-mean SSD of a ``refine_window_px`` window at d - 1, d, d + 1 (right image resampled
    linearly), against SGM's "pixel locking" (sub-pixel estimates biased towards integers).  At half
    resolution on the sim's walls it halves the disparity error and removes a +0.1 px bias (~3 ms),
    but on Middlebury bad pixels rise from 8.7 % to 9.6 % and the depth error from 0.44 % to 0.49 %:
    off by default.
    min_depth_m, max_depth_m: points outside are dropped (max also bounds stereo's depth noise, which
    grows with depth squared).  stride_px: keep every stride-th match-grid pixel in each direction
    (default 2: about 32 k points per 640x480 frame, plenty for 0.1 m voxels).  outlier: "none",
    "statistical" or "radius" (open3d; tens to hundreds of ms: off by default); outlier_neighbours,
    outlier_std_ratio, outlier_radius_m: their parameters.
    """

    method: str = "sgbm3way"
    scale: float = 1.0
    scale_rows: float | None = 0.5
    num_disparities_px: int = 64
    min_disparity_px: int = 0
    block_size_px: int = 5
    p1_per_px: int = 2
    p2_per_px: int = 8
    uniqueness_pct: int = 10
    speckle_window_px: int = 600
    speckle_range_px: int = 2
    lr_max_diff_px: int = 1
    min_texture: float = 1.0
    pad_left: bool = False
    subpixel_refine: bool = False
    refine_window_px: int = 7
    min_depth_m: float = 0.3
    max_depth_m: float = 12.0
    stride_px: int = 2
    outlier: str = "none"
    outlier_neighbours: int = 12
    outlier_std_ratio: float = 2.0
    outlier_radius_m: float = 0.15

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field if the configuration is unusable."""
        if self.method not in METHODS:
            raise ValueError(f"stereo.method must be one of {METHODS}, got {self.method!r}")
        if self.outlier not in OUTLIER_FILTERS:
            raise ValueError(f"stereo.outlier must be one of {OUTLIER_FILTERS}, got {self.outlier!r}")
        ints = (("num_disparities_px", 16, 1024), ("min_disparity_px", -512, 512), ("block_size_px", 3, 21),
                ("p1_per_px", 0, 256), ("p2_per_px", 1, 1024),
                ("uniqueness_pct", 0, 100), ("speckle_window_px", 0, 10000), ("speckle_range_px", 0, 64),
                ("lr_max_diff_px", -1, 64), ("stride_px", 1, 64), ("outlier_neighbours", 1, 200),
                ("refine_window_px", 3, 31))
        for name, lo, hi in ints:
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise ValueError(f"stereo.{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if self.p2_per_px <= self.p1_per_px:
            raise ValueError("stereo.p2_per_px must exceed stereo.p1_per_px")
        if self.block_size_px % 2 == 0:
            raise ValueError(f"stereo.block_size_px must be odd, got {self.block_size_px}")
        floats = (("scale", 0.25, 1.0), ("min_depth_m", 0.0, 1e3), ("max_depth_m", 0.01, 1e4),
                  ("outlier_std_ratio", 0.1, 100.0), ("min_texture", 0.0, 100.0), ("outlier_radius_m", 1e-3, 100.0))
        for name, lo, hi in floats:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"stereo.{name} must be a number in [{lo}, {hi}], got {v!r}")
        if self.scale_rows is not None and (not isinstance(self.scale_rows, (int, float))
                                            or not math.isfinite(self.scale_rows)
                                            or not 0.25 <= self.scale_rows <= 1.0):
            raise ValueError(f"stereo.scale_rows must be None or a number in [0.25, 1.0], got {self.scale_rows!r}")
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError("stereo.min_depth_m must be below stereo.max_depth_m")


@dataclass(frozen=True, slots=True)
class DepthImage:
    """Depth of the (rectified) left image on the match grid, with the intrinsics of that grid.

    ``depth_m`` (H, W) float32, NaN where there is no estimate; optical-frame z.  ``r_cam_rect``
    rotates rectified-frame vectors into the frame's original left optical frame (identity when the
    pair came rectified).  ``origin_ned_m``: the left optical centre at capture, local NED.
    """

    depth_m: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    r_cam_rect: np.ndarray
    origin_ned_m: np.ndarray


@dataclass(frozen=True, slots=True)
class Rectification:
    """Rectification maps for one calibration and image size, and the rectified pinhole."""

    map_left: tuple[np.ndarray, np.ndarray]
    map_right: tuple[np.ndarray, np.ndarray]
    calibration: StereoCalibration      # of the rectified pair (rectified=True)
    r_cam_rect: np.ndarray              # rectified left frame -> original left optical frame


def depth_from_disparity(disparity_px: np.ndarray, fx_px: float, baseline_m: float,
                         doffs_px: float = 0.0) -> np.ndarray:
    """depth = fx * B / (d + doffs), in metres; NaN where the disparity is NaN or d + doffs <= 0."""
    d = np.asarray(disparity_px, dtype=np.float32) + np.float32(doffs_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(fx_px * baseline_m) / d
    z[~(d > 0)] = np.nan
    return z


def rectification_for(calibration: StereoCalibration, width: int, height: int) -> Rectification:
    """Compute the rectification of an unrectified pair (OpenCV ``stereoRectify``, zero disparity at
    infinity, alpha 0: only valid pixels).  Raises ``FrameError`` if the calibration is incomplete."""
    calibration.validate()
    if calibration.rectified:
        raise FrameError("calibration says the pair is already rectified")
    try:
        k1, k2 = np.asarray(calibration.k_left, float), np.asarray(calibration.k_right, float)
        d1, d2 = np.asarray(calibration.d_left, float), np.asarray(calibration.d_right, float)
        r, t = np.asarray(calibration.r, float), np.asarray(calibration.t_m, float).reshape(3, 1)
        if k1.shape != (3, 3) or k2.shape != (3, 3) or r.shape != (3, 3):
            raise ValueError("k_left, k_right and r must be 3x3")
        if not all(np.all(np.isfinite(a)) for a in (k1, k2, d1, d2, r, t)):
            raise ValueError("calibration holds non-finite numbers")
        size = (int(width), int(height))
        r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(k1, d1, k2, d2, size, r, t,
                                                             flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
        ml = cv2.initUndistortRectifyMap(k1, d1, r1, p1, size, cv2.CV_16SC2)
        mr = cv2.initUndistortRectifyMap(k2, d2, r2, p2, size, cv2.CV_16SC2)
    except (ValueError, TypeError, cv2.error) as exc:
        raise FrameError(f"cannot rectify with this calibration: {exc}") from None
    fx = float(p1[0, 0])
    baseline = float(-p2[0, 3] / p2[0, 0])
    if not (fx > 0 and baseline > 0):
        raise FrameError(f"rectification gives fx {fx:.3f} and baseline {baseline:.4f} m: is the right "
                         "camera on the left (t_m[0] must be negative)?")
    cal = StereoCalibration(fx=fx, fy=float(p1[1, 1]), cx=float(p1[0, 2]), cy=float(p1[1, 2]),
                            baseline_m=baseline, rectified=True)
    return Rectification(ml, mr, cal, r1.T.copy())


def _local_std(img: np.ndarray, win: int = 7) -> np.ndarray:
    f = img.astype(np.float32)
    mean = cv2.boxFilter(f, -1, (win, win))
    sq = cv2.boxFilter(f * f, -1, (win, win))
    return np.sqrt(np.maximum(sq - mean * mean, 0.0))


def _gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 2:
        return img
    raise FrameError(f"image must be HxW mono or HxWx3 colour, got shape {img.shape}")


class StereoMatcher:
    """Disparity, depth and points from stereo pairs (one ``StereoConfig``; reuse it across frames).
    One caller at a time: the OpenCV matcher object and the rectification cache are not shared safely
    between threads (give each worker thread its own matcher)."""

    def __init__(self, config: StereoConfig = StereoConfig(), *, cache_size: int = 4) -> None:
        config.validate()
        self.config = config
        s = config.scale
        self._num_disp = max(16, int(math.ceil(config.num_disparities_px * s / 16.0)) * 16)
        self._min_disp = int(round(config.min_disparity_px * s))
        bs = config.block_size_px
        if config.method == "bm":
            m = cv2.StereoBM_create(numDisparities=self._num_disp, blockSize=max(5, bs))
            m.setMinDisparity(self._min_disp)
            m.setUniquenessRatio(config.uniqueness_pct)
            m.setTextureThreshold(10)
        else:
            mode = cv2.STEREO_SGBM_MODE_SGBM_3WAY if config.method == "sgbm3way" else cv2.STEREO_SGBM_MODE_SGBM
            m = cv2.StereoSGBM_create(minDisparity=self._min_disp, numDisparities=self._num_disp,
                                      blockSize=bs, P1=config.p1_per_px * bs * bs,
                                      P2=config.p2_per_px * bs * bs, preFilterCap=63,
                                      uniquenessRatio=config.uniqueness_pct, mode=mode)
        m.setSpeckleWindowSize(config.speckle_window_px)
        m.setSpeckleRange(config.speckle_range_px)
        m.setDisp12MaxDiff(config.lr_max_diff_px)
        self._matcher = m
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = cache_size
        self._grids: dict = {}

    # ---------------------------------------------------------------- disparity
    def _check_pair(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        for eye, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.dtype != np.uint8:
                raise FrameError(f"{eye} image must be a uint8 numpy array")
        if left.shape != right.shape:
            raise FrameError(f"left image is {left.shape}, right is {right.shape}: sizes must match")
        gl, gr = _gray(left), _gray(right)
        h, w = gl.shape
        need = self.config.num_disparities_px + self.config.block_size_px + 2
        if w < need or h < self.config.block_size_px + 2:
            raise FrameError(f"images {w}x{h} are too small for {self.config.num_disparities_px} disparities")
        return gl, gr

    def _grid(self, width: int, height: int) -> tuple[int, int]:
        """(columns, rows) of the match grid for an input size."""
        sx = self.config.scale
        sy = sx if self.config.scale_rows is None else self.config.scale_rows
        return max(1, int(round(width * sx))), max(1, int(round(height * sy)))

    def _match(self, gl: np.ndarray, gr: np.ndarray) -> np.ndarray:
        """Disparity on the match grid, in match-grid pixels; NaN where invalid."""
        size = self._grid(gl.shape[1], gl.shape[0])
        if size != (gl.shape[1], gl.shape[0]):
            gl = cv2.resize(gl, size, interpolation=cv2.INTER_AREA)
            gr = cv2.resize(gr, size, interpolation=cv2.INTER_AREA)
        pad = self._num_disp + max(self._min_disp, 0) if self.config.pad_left else 0
        if pad:
            gl = cv2.copyMakeBorder(gl, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
            gr = cv2.copyMakeBorder(gr, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self._matcher.compute(gl, gr)
        if pad:
            raw, gl, gr = raw[:, pad:], gl[:, pad:], gr[:, pad:]
        disp = raw.astype(np.float32) * np.float32(1.0 / 16.0)
        invalid = raw < self._min_disp * 16
        if self.config.min_texture > 0:
            invalid |= _local_std(gl) < np.float32(self.config.min_texture)
        if self.config.subpixel_refine:
            disp = self._refine(gl, gr, np.where(invalid, np.float32(0.0), disp))
        disp[invalid] = np.nan
        return disp

    def _refine(self, gl: np.ndarray, gr: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Sub-pixel re-estimate: parabola through zero-mean SSD costs at d - 1, d, d + 1."""
        h, w = gl.shape
        grid = self._grids.get((h, w))
        if grid is None:
            grid = (np.broadcast_to(np.arange(w, dtype=np.float32), (h, w)).copy(),
                    np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).copy())
            self._grids = {(h, w): grid}
        xs, ys = grid
        left = gl.astype(np.float32)
        right = gr.astype(np.float32)
        win = (self.config.refine_window_px, self.config.refine_window_px)
        base = xs - disp
        costs = []
        for delta in (-1.0, 0.0, 1.0):
            shifted = cv2.remap(right, base - np.float32(delta), ys, cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
            diff = left - shifted
            mean = cv2.boxFilter(diff, -1, win)
            costs.append(cv2.boxFilter(diff * diff, -1, win) - mean * mean)
        c_m, c_0, c_p = costs
        curv = c_m - 2.0 * c_0 + c_p
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(curv > 1e-6, 0.5 * (c_m - c_p) / curv, 0.0)
        return disp + np.clip(off, -1.0, 1.0).astype(np.float32)

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity of a rectified pair at the input resolution, in input pixels (float32, NaN = none).
        When ``scale`` < 1 the match-grid result is scaled and upsampled (nearest)."""
        gl, gr = self._check_pair(left, right)
        disp = self._match(gl, gr)
        if disp.shape != gl.shape:
            disp *= np.float32(gl.shape[1] / disp.shape[1])          # to input pixels
            disp = cv2.resize(disp, (gl.shape[1], gl.shape[0]), interpolation=cv2.INTER_NEAREST)
        return disp

    # ---------------------------------------------------------------- rectification
    def rectification(self, calibration: StereoCalibration, width: int, height: int) -> Rectification:
        """Cached ``rectification_for`` (a few calibrations, least recently used dropped)."""
        key = (calibration, width, height)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        rect = rectification_for(calibration, width, height)
        self._cache[key] = rect
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return rect

    # ---------------------------------------------------------------- frames
    def depth_image(self, frame: StereoFrame) -> DepthImage:
        """Depth of the left image on the match grid; raises ``FrameError`` on an unusable frame."""
        if not isinstance(frame, StereoFrame):
            raise FrameError(f"expected a StereoFrame, got {type(frame).__name__}")
        frame.validate()
        cal = frame.calibration
        gl, gr = self._check_pair(frame.left, frame.right)
        r_cam_rect = np.eye(3)
        if not cal.rectified:
            rect = self.rectification(cal, frame.width, frame.height)
            gl = cv2.remap(gl, rect.map_left[0], rect.map_left[1], cv2.INTER_LINEAR)
            gr = cv2.remap(gr, rect.map_right[0], rect.map_right[1], cv2.INTER_LINEAR)
            cal, r_cam_rect = rect.calibration, rect.r_cam_rect
        gw, gh = self._grid(frame.width, frame.height)
        sx, sy = gw / frame.width, gh / frame.height
        disp = self._match(gl, gr)
        fx, fy = cal.fx * sx, cal.fy * sy
        cx, cy = (cal.cx + 0.5) * sx - 0.5, (cal.cy + 0.5) * sy - 0.5
        depth = depth_from_disparity(disp, fx, cal.baseline_m, cal.doffs_px * sx)
        origin, _ = camera_pose_ned(frame.position_ned_m, frame.q_body_to_ned_wxyz, frame.mount)
        return DepthImage(depth, fx, fy, cx, cy, r_cam_rect, origin)

    def points_from_frame(self, frame: StereoFrame) -> tuple[np.ndarray, np.ndarray]:
        """(points_ned_m (N, 3) float64, origin_ned_m (3,)): the measured surface points of a frame in
        local NED and the left optical centre they were seen from (for ray casting free space).
        Raises ``FrameError`` on an unusable frame; an empty (0, 3) array when nothing matched."""
        di = self.depth_image(frame)
        cfg = self.config
        z = di.depth_m
        st = cfg.stride_px
        if st > 1:
            z = z[::st, ::st]
        vs, us = np.nonzero((z >= cfg.min_depth_m) & (z <= cfg.max_depth_m))   # NaN compares false
        if len(us) == 0:
            return np.zeros((0, 3)), di.origin_ned_m
        zz = z[vs, us].astype(np.float64)
        u = us.astype(np.float64) * st
        v = vs.astype(np.float64) * st
        pts = np.stack([(u - di.cx) * zz / di.fx, (v - di.cy) * zz / di.fy, zz], axis=1)
        if not np.allclose(di.r_cam_rect, np.eye(3)):
            pts = pts @ di.r_cam_rect.T
        pts_ned = camera_to_ned(pts, frame.position_ned_m, frame.q_body_to_ned_wxyz, frame.mount)
        if cfg.outlier != "none" and len(pts_ned) > cfg.outlier_neighbours:
            pts_ned = remove_outliers(pts_ned, cfg)
        return pts_ned, di.origin_ned_m


def remove_outliers(points: np.ndarray, config: StereoConfig) -> np.ndarray:
    """open3d statistical or radius outlier removal of (N, 3) points, per ``config.outlier``."""
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if config.outlier == "statistical":
        _, idx = pc.remove_statistical_outlier(config.outlier_neighbours, config.outlier_std_ratio)
    elif config.outlier == "radius":
        _, idx = pc.remove_radius_outlier(config.outlier_neighbours, config.outlier_radius_m)
    else:
        return points
    return np.asarray(points)[np.asarray(idx, dtype=np.intp)]


def points_from_frame(frame: StereoFrame, matcher: StereoMatcher | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``StereoMatcher.points_from_frame`` with a default matcher when none is given (build one and
    reuse it for a stream of frames: it caches rectification maps)."""
    return (matcher or StereoMatcher()).points_from_frame(frame)


__all__ = ["DepthImage", "Rectification", "StereoConfig", "StereoMatcher", "depth_from_disparity",
           "points_from_frame", "rectification_for", "remove_outliers"]
