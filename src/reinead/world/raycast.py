"""Visibility by ray casting with Intel Embree 4, the renderer's first stage.

Embree finds, for every ray, the first triangle it hits and the barycentric coordinates of the
hit. Its C API is called directly: scenes are built through ctypes, and rays are traced by a
compiled loop (numba) that calls `rtcIntersect1` without holding the GIL. The renderer casts the
rays of a batch's scenes on a small thread pool, each scene followed by its compiled `interpolate`
stage, one task a thread (`map_shares`), so the cores work together. The library is the one the embreex
wheel ships (a system `libembree4` otherwise). embreex's own Python loop held the GIL for part of
every cast: on the 2-core development machine its two threads cast a batch in 16 ms where one
process a core takes 8.5; this loop takes about 9 on the two threads, with the same hits to the
bit (same library, scene flags and triangle order).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.metadata
import os
import queue
import weakref
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache
from typing import TypeVar

import numpy as np
from numba import njit

from reinead.errors import ConfigError

Result = TypeVar("Result")

# Embree 4's constants (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h, rtcore_scene.h).
SCENE_FLAG_ROBUST = 1 << 2  # as embreex builds its scenes: rays through shared edges do not slip through
GEOMETRY_TRIANGLE = 0
BUFFER_INDEX, BUFFER_VERTEX = 0, 1
FORMAT_UINT3, FORMAT_FLOAT3 = 0x5003, 0x9003
INVALID_ID = 0xFFFFFFFF
NO_HIT_DISTANCE = np.float32(1e37)
# RTCRayHit as 32-bit words: the ray (origin, tnear, direction, time, tfar, mask, id, flags), then
# the hit (normal, u, v, primID, geomID, instID, instPrimID), 16-byte aligned; 24 words cover it.
RAYHIT_WORDS, TFAR, MASK, U, V, PRIM_ID, GEOM_ID, INST_ID = 24, 8, 9, 15, 16, 17, 18, 19


@dataclass(frozen=True)
class Hits:
    """What N rays hit.

    Attributes:
        face_index: N int32 index of the triangle hit, -1 where the ray misses.
        u, v: N float32 Embree barycentric weights of the hit triangle's corners 1 and 2;
            corner 0 weighs 1 - u - v.
        distance: N float32 ray parameter t of the hit (meaningless on a miss); with the
            camera's unnormalised directions this is the depth along the optical axis.
    """

    face_index: np.ndarray
    u: np.ndarray
    v: np.ndarray
    distance: np.ndarray


def embree_library_path() -> str:
    """The Embree 4 shared library: the one the embreex wheel bundles, else the system's."""
    try:
        bundled = [f for f in importlib.metadata.files("embreex") or () if "embree4" in f.name.lower()
                   and not f.name.endswith((".py", ".pyc", ".pxd", ".pyx"))]
    except importlib.metadata.PackageNotFoundError:
        bundled = []
    if bundled:
        return str(bundled[0].locate())
    system = ctypes.util.find_library("embree4")
    if system is None:
        raise ConfigError("no Embree 4 library found: install embreex (pip install embreex), which ships one, "
                          "or the system's libembree4")
    return system


@dataclass(frozen=True)
class Embree:
    """The loaded library, the one device all scenes share (a device per scene fails after about a
    thousand scenes) and `rtcIntersect1`, which the tracing loop calls."""

    library: ctypes.CDLL
    device: int
    intersect: object


@cache
def embree() -> Embree:
    """Embree, loaded once per process."""
    library = ctypes.CDLL(embree_library_path())
    pointer = ctypes.c_void_p
    signatures = {
        "rtcNewDevice": (pointer, [ctypes.c_char_p]),
        "rtcGetDeviceError": (ctypes.c_int, [pointer]),
        "rtcNewScene": (pointer, [pointer]),
        "rtcSetSceneFlags": (None, [pointer, ctypes.c_int]),
        "rtcNewGeometry": (pointer, [pointer, ctypes.c_int]),
        "rtcSetSharedGeometryBuffer": (None, [pointer, ctypes.c_int, ctypes.c_uint, ctypes.c_int, pointer,
                                              ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t]),
        "rtcCommitGeometry": (None, [pointer]),
        "rtcAttachGeometry": (ctypes.c_uint, [pointer, pointer]),
        "rtcReleaseGeometry": (None, [pointer]),
        "rtcCommitScene": (None, [pointer]),
        "rtcReleaseScene": (None, [pointer]),
    }
    for name, (result, arguments) in signatures.items():
        function = getattr(library, name)
        function.restype, function.argtypes = result, arguments
    intersect = ctypes.CFUNCTYPE(None, pointer, pointer, pointer)(("rtcIntersect1", library))
    device = library.rtcNewDevice(None)
    if device is None:
        raise RuntimeError(f"Embree ({embree_library_path()}) could not create a device")
    return Embree(library, device, intersect)


class RayCaster:
    """An Embree scene of one triangle soup, built once and queried many times."""

    def __init__(self, triangles: np.ndarray) -> None:
        """Args: triangles, F x 3 x 3 corner positions."""
        api = embree()
        corners = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3)
        # Shared vertex buffers must stay readable 16 bytes past their end (Embree's SSE loads).
        self._vertices = np.zeros((len(corners) + 2, 3), np.float32)
        self._vertices[:len(corners)] = corners
        self._indices = np.arange(len(corners), dtype=np.uint32).reshape(-1, 3)
        lib, scene = api.library, api.library.rtcNewScene(api.device)
        lib.rtcSetSceneFlags(scene, SCENE_FLAG_ROBUST)
        geometry = lib.rtcNewGeometry(api.device, GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_VERTEX, 0, FORMAT_FLOAT3, self._vertices.ctypes.data, 0, 12,
                                       len(corners))
        lib.rtcSetSharedGeometryBuffer(geometry, BUFFER_INDEX, 0, FORMAT_UINT3, self._indices.ctypes.data, 0, 12,
                                       len(self._indices))
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(scene)
        error = lib.rtcGetDeviceError(api.device)
        if error:
            lib.rtcReleaseScene(scene)
            raise RuntimeError(f"Embree could not build a scene of {len(self._indices)} triangles (error {error})")
        self._scene = scene
        weakref.finalize(self, lib.rtcReleaseScene, scene)

    def cast(self, origins: np.ndarray, directions: np.ndarray, turn: np.ndarray | None = None) -> Hits:
        """First hits of N rays (N x 3 float32 origins and directions); it holds no GIL while it traces.
        With `turn` (3 x 3 float32), the rays' directions are `directions @ turn`, computed as it
        traces (a camera's rays from its own frame into the world, with no N x 3 array between),
        in fused multiply-adds where the CPU has them: on the development machine numpy's matmul
        (OpenBLAS) rounds them so too, and the renders are the same to the bit."""
        origins = np.asarray(origins, np.float32)  # as it comes: a broadcast origin is not copied
        directions = np.asarray(directions, np.float32)
        count = len(directions)
        hits = Hits(np.empty(count, np.int32), np.empty(count, np.float32), np.empty(count, np.float32),
                    np.empty(count, np.float32))
        turned = turn is not None
        _trace(embree().intersect, self._scene, origins, directions, turned,
               np.asarray(turn, np.float32) if turned else NO_TURN, hits.face_index, hits.u, hits.v, hits.distance)
        return hits


NO_TURN = np.eye(3, dtype=np.float32)


@njit(nogil=True, cache=True, fastmath={"contract"})
def _trace(intersect, scene, origins, directions, turned, turn, face, u, v, distance):  # pragma: no cover
    """Embree's first hit of every ray, one `rtcIntersect1` each (as embreex sets its rays up); the
    ray's direction `directions[ray] @ turn` where `turned`."""
    storage = np.empty(RAYHIT_WORDS + 4, np.float32)
    start = (-storage.ctypes.data % 16) // 4  # RTCRayHit is 16-byte aligned
    words = storage[start:start + RAYHIT_WORDS]
    flags = words.view(np.uint32)
    for ray in range(directions.shape[0]):
        for k in range(3):
            words[k] = origins[ray, k]
            if turned:  # accumulated from 0 in this order, as OpenBLAS's kernel does
                turned_k = np.float32(0.0)
                for j in range(3):
                    turned_k += directions[ray, j] * turn[j, k]
                words[4 + k] = turned_k
            else:
                words[4 + k] = directions[ray, k]
        words[3], words[7], words[TFAR] = 0.0, 0.0, NO_HIT_DISTANCE
        flags[MASK], flags[MASK + 1], flags[MASK + 2] = INVALID_ID, 0, 0
        flags[PRIM_ID], flags[GEOM_ID], flags[INST_ID] = INVALID_ID, INVALID_ID, INVALID_ID
        intersect(scene, words.ctypes.data, 0)
        face[ray] = -1 if flags[GEOM_ID] == INVALID_ID else np.int32(flags[PRIM_ID])
        u[ray], v[ray], distance[ray] = words[U], words[V], words[TFAR]


def worker_count() -> int:
    """Threads of the worker pool: one a core, the cores shared among the processes a launcher
    such as torchrun starts on this machine (LOCAL_WORLD_SIZE)."""
    return max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", "1")))


WORKER_PREFIX = "reinead-render"
"""The names of the pool's threads begin with it (`bench render` counts their CPU)."""


@cache
def worker_pool() -> ThreadPoolExecutor:
    """The process-wide pool the renderer spreads its per-scene work over."""
    return ThreadPoolExecutor(max_workers=worker_count(), thread_name_prefix=WORKER_PREFIX)


def map_shares(work: Callable[[int], Result], count: int) -> list[Result]:
    """[work(0), ..., work(count - 1)], computed on the worker pool in one task a worker, each
    taking the next index left until none is: a task an index (a scene of a render) cost a sixth
    of a batch's ray casting in the pool's hand-overs (64 scenes: 8.4 ms against 6.9 on 2
    cores), and a fixed share each left one worker idle while the other finished."""
    indices: queue.SimpleQueue[int] = queue.SimpleQueue()
    for index in range(count):
        indices.put(index)
    results: list[Result] = [None] * count  # type: ignore[list-item]

    def drain(_: int) -> None:
        while True:
            try:
                index = indices.get_nowait()
            except queue.Empty:
                return
            results[index] = work(index)

    list(worker_pool().map(drain, range(min(worker_count(), count))))
    return results
