"""Visibility by ray casting with Intel Embree (through embreex), the renderer's first stage.

Embree finds, for every ray, the first triangle it hits and the barycentric coordinates of
the hit. embreex releases the GIL while it traces, so the renderer casts the rays of the scenes
of a batch on a small thread pool, one task per scene (followed by that scene's compiled
`interpolate` stage, which releases it too), and the CPU's cores work together. Two threads cast
a batch about 1.4 times as fast as one on the 2-core development machine, as fast as they sort
two arrays with numpy (`np.sort`, which holds no lock): the machine's limit, not the GIL's.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache

import numpy as np
from embreex import rtcore, rtcore_scene
from embreex.mesh_construction import TriangleMesh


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


@cache
def embree_device() -> rtcore.EmbreeDevice:
    """The one Embree device all scenes share: a device per scene fails after about a thousand."""
    return rtcore.EmbreeDevice()


class RayCaster:
    """An Embree scene of one triangle soup, built once and queried many times."""

    def __init__(self, triangles: np.ndarray) -> None:
        """Args: triangles, F x 3 x 3 corner positions."""
        self._scene = rtcore_scene.EmbreeScene(embree_device())
        self._mesh = TriangleMesh(self._scene, np.ascontiguousarray(triangles, dtype=np.float32))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """First hits of N rays (N x 3 float32 origins and directions)."""
        result = self._scene.run(
            np.ascontiguousarray(origins, np.float32),
            np.ascontiguousarray(directions, np.float32),
            output=1,
        )
        face = np.where(result["geomID"] >= 0, result["primID"], -1).astype(np.int32)
        return Hits(face, result["u"], result["v"], result["tfar"])


def worker_count() -> int:
    """Threads of the worker pool: one a core, the cores shared among the processes a launcher
    such as torchrun starts on this machine (LOCAL_WORLD_SIZE)."""
    return max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", "1")))


@cache
def worker_pool() -> ThreadPoolExecutor:
    """The process-wide pool the renderer spreads its per-scene work over."""
    return ThreadPoolExecutor(max_workers=worker_count(), thread_name_prefix="reinead-render")
