"""The paper's camera (appendix B): state s_t = (yaw h, pitch v), E_t = [R^y(h) R^x(v) | T].

R_t = R^y(h) R^x(v) is the camera's orientation in the world (its columns are the camera's
axes) and T = (0, 0, d) is a translation that does not depend on the state, so the camera
orbits the object's centre at distance d and always looks at it. The paper writes the
extrinsic as [R_t | T] in the row-vector convention of PyTorch3D, the engine it renders
with (X_cam = X R_t + T); for column vectors the same map is X_cam = R_t^T X + T, which is
what `Camera.extrinsic` returns. Camera coordinates are PyTorch3D's too: x to the left of
the image, y up, z forward (the depth). So the front view (h = v = 0) looks from -z
towards +z, a positive pitch looks down on the object from above, and a positive yaw
moves the camera towards -x.

The API takes degrees; the matrices are the paper's, in radians inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import torch

from reinead.errors import ConfigError


def rotation_yaw(yaw_deg: float) -> np.ndarray:
    """R^y(h): rotation about the vertical y axis, 3 x 3 float64."""
    h = math.radians(yaw_deg)
    c, s = math.cos(h), math.sin(h)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_pitch(pitch_deg: float) -> np.ndarray:
    """R^x(v): rotation about the horizontal x axis, 3 x 3 float64."""
    v = math.radians(pitch_deg)
    c, s = math.cos(v), math.sin(v)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotations_torch(states: torch.Tensor) -> torch.Tensor:
    """R_t = R^y(h) R^x(v) of B x 2 states (yaw, pitch) in degrees, B x 3 x 3, differentiable in
    the states: `Camera.rotation`'s matrices in torch."""
    h, v = torch.deg2rad(states[:, 0]), torch.deg2rad(states[:, 1])
    zero, one = torch.zeros_like(h), torch.ones_like(h)
    yaw = torch.stack([torch.cos(h), zero, torch.sin(h), zero, one, zero, -torch.sin(h), zero, torch.cos(h)], 1)
    pitch = torch.stack([one, zero, zero, zero, torch.cos(v), -torch.sin(v), zero, torch.sin(v), torch.cos(v)], 1)
    return yaw.view(-1, 3, 3) @ pitch.view(-1, 3, 3)


@dataclass(frozen=True)
class Camera:
    """A perspective pinhole camera at a fixed distance from the object's centre.

    Attributes:
        image_size: height and width of the square image in pixels (at least 16).
        fov_deg: full field of view, the paper's 60 degrees.
        distance: distance from the camera to the object's centre; objects fit a unit box.
    """

    image_size: int = 64
    fov_deg: float = 60.0
    distance: float = 1.5

    def __post_init__(self) -> None:
        if self.image_size < 16:
            raise ConfigError(f"image size must be at least 16 pixels, got {self.image_size}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ConfigError(f"field of view must lie in (0, 180) degrees, got {self.fov_deg}")
        if self.distance <= 0.0:
            raise ConfigError(f"camera distance must be positive, got {self.distance}")

    @property
    def focal(self) -> float:
        """Focal length in pixels: (W / 2) / tan(fov / 2)."""
        return 0.5 * self.image_size / math.tan(math.radians(self.fov_deg) / 2.0)

    def intrinsic(self) -> np.ndarray:
        """K, 3 x 3: focal length on the diagonal, principal point at the image centre."""
        f, c = self.focal, self.image_size / 2.0
        return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])

    def rotation(self, yaw_deg: float, pitch_deg: float) -> np.ndarray:
        """R_t = R^y(h) R^x(v), 3 x 3."""
        return rotation_yaw(yaw_deg) @ rotation_pitch(pitch_deg)

    def extrinsic(self, yaw_deg: float, pitch_deg: float) -> np.ndarray:
        """World to camera coordinates for column vectors, 4 x 4: [[R_t^T, T], [0, 1]]."""
        extrinsic = np.eye(4)
        extrinsic[:3, :3] = self.rotation(yaw_deg, pitch_deg).T
        extrinsic[:3, 3] = (0.0, 0.0, self.distance)
        return extrinsic

    def position(self, yaw_deg: float, pitch_deg: float) -> np.ndarray:
        """The camera centre in world coordinates, C = -R_t T."""
        return -self.rotation(yaw_deg, pitch_deg) @ np.array([0.0, 0.0, self.distance])

    def to_camera(self, points: np.ndarray, yaw_deg: float, pitch_deg: float) -> np.ndarray:
        """N x 3 world points in camera coordinates (x left, y up, z the depth)."""
        return points @ self.rotation(yaw_deg, pitch_deg) + np.array([0.0, 0.0, self.distance])

    def project(self, points: np.ndarray, yaw_deg: float, pitch_deg: float) -> np.ndarray:
        """Pixel coordinates (column, row) of N x 3 world points, N x 2 (row 0 at the top)."""
        cam = self.to_camera(points, yaw_deg, pitch_deg)
        centre = self.image_size / 2.0
        col = centre - self.focal * cam[:, 0] / cam[:, 2]
        row = centre - self.focal * cam[:, 1] / cam[:, 2]
        return np.stack([col, row], axis=1)

    def pixel_rays(
        self, pixels: np.ndarray, yaw_deg: float, pitch_deg: float, resolution: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rays through N x 2 pixel positions (column, row) of an image `resolution` wide.

        The directions are not normalised: a direction is R_t ((c - col) / f, (c - row) / f, 1),
        so the ray parameter t of a hit is its depth along the optical axis.

        Returns:
            origins, directions: N x 3 float32.
        """
        res = self.image_size if resolution is None else resolution
        focal, centre = self.focal * res / self.image_size, res / 2.0
        local = np.stack([
            (centre - pixels[:, 0]) / focal,
            (centre - pixels[:, 1]) / focal,
            np.ones(len(pixels)),
        ], axis=1)
        directions = local @ self.rotation(yaw_deg, pitch_deg).T
        origins = np.broadcast_to(self.position(yaw_deg, pitch_deg), directions.shape)
        return origins.astype(np.float32), directions.astype(np.float32)

    def rays(self, states: np.ndarray, resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rays through the pixel centres for B states (yaw, pitch) in degrees.

        Args:
            states: B x 2 array of (yaw, pitch) in degrees.
            resolution: pixels per side, the image size times the supersampling factor.

        Returns:
            origins, directions: B x (R * R) x 3 float32 arrays, rows in raster order.
        """
        res = self.image_size if resolution is None else resolution
        states = np.asarray(states, dtype=np.float64).reshape(-1, 2)
        cols, rows = np.meshgrid(np.arange(res) + 0.5, np.arange(res) + 0.5)
        pixels = np.stack([cols.ravel(), rows.ravel()], axis=1)
        pairs = [self.pixel_rays(pixels, yaw, pitch, res) for yaw, pitch in states]
        return np.stack([o for o, _ in pairs]), np.stack([d for _, d in pairs])


@cache
def pixel_directions(camera: Camera, resolution: int) -> np.ndarray:
    """(R * R) x 3 camera-frame ray directions through the pixel centres, raster order."""
    cols, rows = np.meshgrid(np.arange(resolution) + 0.5, np.arange(resolution) + 0.5)
    pixels = np.stack([cols.ravel(), rows.ravel()], axis=1)
    _, directions = camera.pixel_rays(pixels, 0.0, 0.0, resolution)
    return directions
