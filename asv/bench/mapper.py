"""``asv bench mapper``: stereo pair → map update latency and rate, queries, memory, against alternatives.

For: issue 4's figures — stereo pair → map update at 640×480 on one core (target ≥ 15 Hz), clearance
queries per second, memory of a 40 × 40 × 15 m map at 0.1 m — and the measurement behind the choice of
data structure: the same frames inserted into our dense int8 grid (``mapper.occupancy``), into OctoMap
(``pyoctomap``, with ray casting and its dynamic EDT) and into open3d's ``VoxelBlockGrid`` (TSDF; keeps
surfaces only, no free/unknown space), side by side in one run.

Consumes: the plant world, the simulator's camera (``sim_autopilot.camera.StereoCamera``; rendering is
not timed) and the stereo front end (``mapper.stereo``).  Produces ``Figure`` rows (method, stage).
Single-threaded: ``cv2.setNumThreads(1)``, OMP/numba threads 1, so that rates are those of one core.
Also: the capped EDT (ours, numba) vs scipy's exact EDT on the same region, the numba compile time, and
the map's precision/recall against the world after the flight.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from asv.bench.report import Figure, percentile  # noqa: E402
from asv_common.resources import config_path  # noqa: E402



def add_arguments(p) -> None:
    p.add_argument("--frames", type=int, default=20, help="stereo frames flown past the plant (default 20)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--no-alternatives", action="store_true", help="skip OctoMap and VoxelBlockGrid")
    p.add_argument("--no-jit", action="store_true", help="skip the numba compile-time measurement")
    p.add_argument("--no-component", action="store_true", help="skip the zenoh MappingComponent latency")


def _poses(n: int):
    """A pass along the plant's wall_a, past the pallet stack, at 2.5–3.5 m height, yawing a little."""
    from asv_common.mathx import quat_from_euler
    out = []
    for i in range(n):
        t = i / max(1, n - 1)
        e = -6.0 + 12.0 * t
        nn = 11.0 + 3.0 * math.sin(math.pi * t)
        yaw = 0.35 * math.sin(2 * math.pi * t)
        out.append(SimpleNamespace(pos_ned_m=(nn, e, -3.0 - 0.5 * math.cos(math.pi * t)),
                                   q_wxyz=quat_from_euler(0.0, 0.0, yaw)))
    return out


def _ms(xs):
    return [1e3 * x for x in xs]


def run(args) -> list[Figure]:
    import cv2
    cv2.setNumThreads(1)
    from mapper.config import MapperConfig
    from mapper.occupancy import OccupancyMap
    from mapper.pipeline import MapUpdater
    from mapper.stereo import StereoMatcher
    from asv_common.world import load_world
    from sim_autopilot.camera import CameraConfig, StereoCamera

    figs: list[Figure] = []
    world = load_world(config_path("worlds", "plant.yaml"))
    cam = StereoCamera(world, CameraConfig(width_px=args.width, height_px=args.height))
    poses = _poses(args.frames)
    frames = [cam.render(p, 1_000_000 + 100_000 * i) for i, p in enumerate(poses)]
    res = f"{args.width}x{args.height}"
    matcher = StereoMatcher()

    # warm up compiled code on a throwaway map (compile time is measured separately)
    warm = OccupancyMap(MapperConfig(), (0, 0, -2), (2, 2, 0))
    warm.insert_rays((0.5, 0.5, -1), np.array([[1.5, 1.5, -1.5]]))
    warm.clearance_m(np.zeros((1, 3)))

    # ---- ours: stereo + dense grid, per frame; clearance refreshed after each frame (as the monitor would)
    m = OccupancyMap.from_world(world)
    up = MapUpdater(m, matcher)
    stereo_s, insert_s, total_s, refresh_s, pts_n = [], [], [], [], []
    clouds = []
    for f in frames:
        t0 = time.perf_counter()
        pts, origin = matcher.points_from_frame(f)
        t1 = time.perf_counter()
        r = up.integrate_points(pts, origin, f.timestamp_us)
        t2 = time.perf_counter()
        m.refresh_clearance()
        t3 = time.perf_counter()
        if not r.accepted:
            continue
        clouds.append((pts, origin, f))
        stereo_s.append(t1 - t0)
        insert_s.append(t2 - t1)
        total_s.append(t2 - t0)
        refresh_s.append(t3 - t2)
        pts_n.append(len(pts))
    ctx = dict(method="dense int8 grid (ours)", resolution=res)
    figs += [
        Figure("stereo matching p50", percentile(_ms(stereo_s), 50), "ms", dict(ctx, stage="stereo")),
        Figure("map insertion p50", percentile(_ms(insert_s), 50), "ms", dict(ctx, stage="insert")),
        Figure("map insertion p95", percentile(_ms(insert_s), 95), "ms", dict(ctx, stage="insert")),
        Figure("pair -> map update p50", percentile(_ms(total_s), 50), "ms", dict(ctx, stage="stereo+insert")),
        Figure("pair -> map update p95", percentile(_ms(total_s), 95), "ms", dict(ctx, stage="stereo+insert")),
        Figure("pair -> map update rate", len(total_s) / max(1e-9, sum(total_s)), "Hz",
               dict(ctx, stage="stereo+insert", target=">= 15")),
        Figure("points per frame (mean)", float(np.mean(pts_n)) if pts_n else 0.0, "points", ctx),
        Figure("insertion rate", sum(pts_n) / max(1e-9, sum(insert_s)), "points/s", dict(ctx, stage="insert")),
        Figure("clearance refresh after a frame p50", percentile(_ms(refresh_s), 50), "ms",
               dict(ctx, stage="edt (dirty box + cap)")),
        Figure("clearance refresh after a frame p95", percentile(_ms(refresh_s), 95), "ms",
               dict(ctx, stage="edt (dirty box + cap)")),
    ]
    figs += _queries(m, ctx)
    figs += _quality(m, world, clouds, ctx)
    figs += _memory_dense()
    figs += _edt_compare(m)
    if not args.no_alternatives:
        figs += _octomap(clouds, world, m)
        figs += _voxel_block_grid(clouds, matcher)
    if not getattr(args, "no_component", False):
        figs += _component(world, frames)
    if not args.no_jit:
        figs += _jit_time()
    return figs


def _component(world, frames) -> list[Figure]:
    """Frame published on zenoh → integrated (and clearance refreshed) by ``MappingComponent``."""
    import asyncio
    import json

    import zenoh

    from companion.mapping import MappingComponent
    from mapper.occupancy import OccupancyMap

    def session(**kw):
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("scouting/multicast/enabled", "false")
        for k, v in kw.items():
            c.insert_json5(f"{k}/endpoints", json.dumps(v))
        return zenoh.open(c)

    import socket
    with socket.socket() as s_:
        s_.bind(("127.0.0.1", 0))
        port = s_.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    a, b = session(listen=[ep]), session(connect=[ep])
    payloads = [f.encode() for f in frames]

    class _Clock:
        def now_s(self):
            return time.monotonic()

        async def sleep(self, s):
            await asyncio.sleep(s)

    async def main():
        m = OccupancyMap.from_world(world)
        comp = MappingComponent(a, "bench", m, _Clock(), summary_period_s=1.0)
        pub = b.declare_publisher("asv/bench/sensors/stereo")
        lat = []
        async with asyncio.TaskGroup() as tg:
            await comp.start(tg)
            while not comp.ready:
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.5)
            for data in payloads:
                n = comp.stats()["frames_integrated"]
                t0 = time.perf_counter()
                pub.put(data)
                while comp.stats()["frames_integrated"] == n and time.perf_counter() - t0 < 10.0:
                    await asyncio.sleep(0.001)
                lat.append(time.perf_counter() - t0)
            await comp.stop()
        return lat

    try:
        lat = asyncio.run(main())
    finally:
        b.close()
        a.close()
    ctx = dict(method="dense int8 grid (ours)", stage="zenoh -> decode -> stereo -> insert -> clearance")
    return [Figure("MappingComponent frame latency p50", percentile(_ms(lat), 50), "ms", ctx),
            Figure("MappingComponent frame latency p95", percentile(_ms(lat), 95), "ms", ctx)]


def _queries(m, ctx) -> list[Figure]:
    rng = np.random.default_rng(0)
    q = rng.uniform(m.bounds_min_ned_m, m.bounds_max_ned_m, (200_000, 3))
    m.clearance_m(q[:10])
    t0 = time.perf_counter()
    for _ in range(5):
        m.clearance_m(q)
    t1 = time.perf_counter()
    for _ in range(5):
        m.state_at(q)
    t2 = time.perf_counter()
    a = rng.uniform(m.bounds_min_ned_m, m.bounds_max_ned_m, (2000, 3))
    b = a + rng.normal(0, 2.0, a.shape)
    t3 = time.perf_counter()
    m.segment_collides(a, b, 0.5)
    t4 = time.perf_counter()
    one = q[:20000]
    t5 = time.perf_counter()
    for p in one:
        m.clearance_m(p)
    t6 = time.perf_counter()
    return [Figure("clearance queries", 5 * len(q) / (t1 - t0), "queries/s", dict(ctx, stage="batch 200k")),
            Figure("clearance queries, one point per call", len(one) / (t6 - t5), "queries/s",
                   dict(ctx, stage="python loop")),
            Figure("occupancy state queries", 5 * len(q) / (t2 - t1), "queries/s", dict(ctx, stage="batch 200k")),
            Figure("segment collision checks", len(a) / (t4 - t3), "segments/s", dict(ctx, stage="~2 m, r 0.5 m"))]


def _quality(m, world, clouds, ctx) -> list[Figure]:
    from scipy import ndimage
    occ = m.occupied_centers_ned_m()
    if len(occ) == 0:
        return []
    sdf = world.signed_distance_m(occ)
    grid = ndimage.binary_dilation(m.occupied_grid(), iterations=1)
    # recall against exact depth from the same poses (the renderer's ground truth)
    from sim_autopilot.camera import ray_distances_m
    from mapper.frames import camera_pose_ned
    hits = []
    for _pts, _o, f in clouds:
        o, r = camera_pose_ned(f.position_ned_m, f.q_body_to_ned_wxyz, f.mount)
        u, v = np.meshgrid(np.linspace(-0.8, 0.8, 40), np.linspace(-0.6, 0.6, 30))
        d = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1) @ r.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t = ray_distances_m(world, np.broadcast_to(o, d.shape), d, 5.5)
        ok = np.isfinite(t) & (t <= 5.5)
        hits.append(o + d[ok] * t[ok, None])
    hits = np.concatenate(hits) if hits else np.zeros((0, 3))
    ijk = np.floor((hits - m.bounds_min_ned_m) / m.resolution_m).astype(int)
    inb = np.all((ijk >= 0) & (ijk < np.array(m.shape)), axis=1)
    recall = float(np.mean(grid[tuple(ijk[inb].T)])) if inb.any() else float("nan")
    occ_n, free_n, unk_n = m.counts()
    box = np.stack(np.meshgrid(np.arange(12.0, 19.5, 0.25), np.arange(-5.0, 5.0, 0.25),
                               np.arange(-4.5, -1.5, 0.25), indexing="ij"), -1).reshape(-1, 3)
    known = float(np.mean(~m.unknown_mask(box)))
    return [Figure("known fraction of the box flown past (12..19.5 N, +-5 E, 1.5..4.5 up)", known, "fraction", ctx),
            Figure("precision (occupied within 1 voxel of geometry)", float(np.mean(np.abs(sdf) <= m.resolution_m)),
                   "fraction", ctx),
            Figure("precision (within 2 voxels)", float(np.mean(np.abs(sdf) <= 2 * m.resolution_m)), "fraction", ctx),
            Figure("recall (seen surfaces <= 5.5 m, within 1 voxel)", recall, "fraction", ctx),
            Figure("cells known after the flight", occ_n + free_n, "cells", ctx)]


def _memory_dense() -> list[Figure]:
    from mapper.config import MapperConfig
    from mapper.occupancy import OccupancyMap
    m = OccupancyMap(MapperConfig(), (0, 0, -15), (40, 40, 0))
    return [Figure("memory, 40x40x15 m at 0.1 m", m.memory_bytes / 2**20, "MiB",
                   dict(method="dense int8 grid (ours)", stage=f"{m.shape} cells, log-odds + clearance"))]


def _edt_compare(m) -> list[Figure]:
    from scipy import ndimage
    from mapper.clearance import edt_squared_cells
    occ = m.occupied_grid()
    nz = np.argwhere(occ)
    lo = np.maximum(nz.min(0) - 20, 0)
    hi = np.minimum(nz.max(0) + 20, np.array(occ.shape))
    sub = np.ascontiguousarray(occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
    cells = int(sub.size)
    t0 = time.perf_counter()
    edt_squared_cells(sub, int(round(m.max_clearance_m / m.resolution_m)) + 1)
    t1 = time.perf_counter()
    ndimage.distance_transform_edt(~sub, sampling=m.resolution_m)
    t2 = time.perf_counter()
    t3 = time.perf_counter()
    m._clear.mark_all_dirty()  # noqa: SLF001 - benchmark of the full refresh
    m.refresh_clearance()
    t4 = time.perf_counter()
    ctx = dict(stage=f"region of {cells / 1e6:.1f} M cells")
    return [Figure("EDT, capped FH (numba, ours)", 1e3 * (t1 - t0), "ms", dict(ctx, method="dense int8 grid (ours)")),
            Figure("EDT, scipy distance_transform_edt", 1e3 * (t2 - t1), "ms", dict(ctx, method="scipy baseline")),
            Figure("clearance full refresh (whole plant map)", 1e3 * (t4 - t3), "ms",
                   dict(method="dense int8 grid (ours)", stage=f"{int(np.prod(m.shape)) / 1e6:.0f} M cells"))]


def _octomap(clouds, world, dense) -> list[Figure]:
    try:
        import pyoctomap
    except ImportError:
        return [Figure("OctoMap", float("nan"), "", dict(method="OctoMap (pyoctomap)", stage="not installed"))]
    tree = pyoctomap.OcTree(0.1)
    tree.setProbHit(0.7)
    tree.setProbMiss(0.4)
    ins, npts = [], 0
    for pts, origin, _f in clouds:
        p = np.ascontiguousarray(pts, dtype=np.float64)
        t0 = time.perf_counter()
        tree.insertPointCloud(p, np.asarray(origin, dtype=np.float64), max_range=6.0, lazy_eval=True)
        tree.updateInnerOccupancy()
        ins.append(time.perf_counter() - t0)
        npts += len(p)
    ctx = dict(method="OctoMap (pyoctomap)", resolution="same frames")
    figs = [Figure("map insertion p50", percentile(_ms(ins), 50), "ms", dict(ctx, stage="insert")),
            Figure("insertion rate", npts / max(1e-9, sum(ins)), "points/s", dict(ctx, stage="insert")),
            Figure("memory after the flight", tree.memoryUsage() / 2**20, "MiB",
                   dict(ctx, stage=f"{tree.getNumLeafNodes()} leaves")),
            Figure("memory, 40x40x15 m at 0.1 m, projected", tree.memoryUsage() / max(1, tree.getNumLeafNodes())
                   * 400 * 400 * 150 / 2**20, "MiB",
                   dict(ctx, stage="bytes per leaf x 24 M cells, all known, before pruning (upper bound)"))]
    rng = np.random.default_rng(0)
    q = rng.uniform([10, -6, -5], [19, 6, -1], (5000, 3))
    t0 = time.perf_counter()
    for p in q:
        n = tree.search(p)
        if n is not None:
            tree.isNodeOccupied(n)
    t1 = time.perf_counter()
    figs.append(Figure("occupancy state queries", len(q) / (t1 - t0), "queries/s", dict(ctx, stage="per point")))
    try:
        t0 = time.perf_counter()
        tree.dynamicEDT_generate(2.0, np.array([9.0, -8.0, -7.0]), np.array([21.0, 8.0, 0.1]))
        tree.dynamicEDT_update(True)
        t1 = time.perf_counter()
        for p in q:
            tree.dynamicEDT_getDistance(p)
        t2 = time.perf_counter()
        figs += [Figure("dynamic EDT build (12x16x7 m box)", 1e3 * (t1 - t0), "ms", dict(ctx, stage="edt")),
                 Figure("clearance queries", len(q) / (t2 - t1), "queries/s", dict(ctx, stage="per point"))]
    except Exception as exc:  # noqa: BLE001 - optional feature of the binding
        figs.append(Figure("dynamic EDT", float("nan"), "", dict(ctx, stage=f"failed: {exc}")))
    # agreement with the dense grid on occupied cells
    occ = dense.occupied_centers_ned_m()
    sample = occ[rng.choice(len(occ), min(3000, len(occ)), replace=False)] if len(occ) else occ
    agree = 0
    for p in sample:
        n = tree.search(p)
        agree += int(n is not None and tree.isNodeOccupied(n))
    figs.append(Figure("agreement: our occupied cells occupied in OctoMap", agree / max(1, len(sample)), "fraction",
                       ctx))
    return figs


def _voxel_block_grid(clouds, matcher) -> list[Figure]:
    import open3d as o3d
    import open3d.core as o3c
    from mapper.frames import camera_pose_ned
    dev = o3c.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight"), attr_dtypes=(o3c.float32, o3c.float32),
                                        attr_channels=((1), (1)), voxel_size=0.1, block_resolution=8,
                                        block_count=40000, device=dev)
    ts = []
    for _pts, _o, f in clouds:
        di = matcher.depth_image(f)
        depth = np.nan_to_num(di.depth_m, nan=0.0).astype(np.float32)
        depth[depth > 6.0] = 0.0
        k = o3c.Tensor(np.array([[di.fx, 0, di.cx], [0, di.fy, di.cy], [0, 0, 1]]), o3c.float64)
        o, r = camera_pose_ned(f.position_ned_m, f.q_body_to_ned_wxyz, f.mount)
        r = r @ di.r_cam_rect
        t_wc = np.eye(4)
        t_wc[:3, :3], t_wc[:3, 3] = r, o
        ext = o3c.Tensor(np.linalg.inv(t_wc), o3c.float64)
        img = o3d.t.geometry.Image(o3c.Tensor(depth))
        t0 = time.perf_counter()
        blocks = vbg.compute_unique_block_coordinates(img, k, ext, 1.0, 6.0)
        vbg.integrate(blocks, img, k, ext, 1.0, 6.0)
        ts.append(time.perf_counter() - t0)
    n_blocks = int(vbg.hashmap().size())
    ctx = dict(method="open3d VoxelBlockGrid (TSDF)", resolution="same frames")
    return [Figure("map insertion p50", percentile(_ms(ts), 50), "ms", dict(ctx, stage="integrate (depth image)")),
            Figure("memory after the flight", n_blocks * 512 * 8 / 2**20, "MiB",
                   dict(ctx, stage=f"{n_blocks} blocks of 8^3 voxels, surfaces only: no free/unknown")),
            Figure("memory, 40x40x15 m at 0.1 m, all blocks", 400 * 400 * 150 * 8 / 2**20, "MiB",
                   dict(ctx, stage="tsdf + weight float32 per voxel (upper bound; it allocates near surfaces)"))]


def _jit_time() -> list[Figure]:
    """Compile time of the numba kernels in a fresh process with an empty cache."""
    code = ("import time, numpy as np\n"
            "t0 = time.perf_counter()\n"
            "from mapper.config import MapperConfig\nfrom mapper.occupancy import OccupancyMap\n"
            "m = OccupancyMap(MapperConfig(), (0, 0, -2), (2, 2, 0))\n"
            "t1 = time.perf_counter()\n"
            "m.insert_rays((0.5, 0.5, -1), np.array([[1.5, 1.5, -1.5]]))\n"
            "t2 = time.perf_counter()\n"
            "m.clearance_m(np.zeros((4, 3)))\n"
            "t3 = time.perf_counter()\n"
            "print(t1 - t0, t2 - t1, t3 - t2)\n")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)      # the child imports asv as this process does
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        cold = [float(x) for x in out.stdout.split()] if out.returncode == 0 else [math.nan] * 3
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        warm = [float(x) for x in out.stdout.split()] if out.returncode == 0 else [math.nan] * 3
    ctx = dict(method="dense int8 grid (ours)", stage="numba")
    return [Figure("import mapper.occupancy (numba)", 1e3 * cold[0], "ms", dict(ctx, stage="import")),
            Figure("JIT compile: ray insertion, empty cache", 1e3 * cold[1], "ms", ctx),
            Figure("JIT compile: EDT, empty cache", 1e3 * cold[2], "ms", ctx),
            Figure("ray insertion first call, cached", 1e3 * warm[1], "ms", ctx),
            Figure("EDT first call, cached", 1e3 * warm[2], "ms", ctx)]
