"""A pinhole camera and the primary rays it shoots (one per pixel centre, row-major)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rays import Rays


@dataclass(frozen=True)
class Camera:
    """Eye, look-at point, up vector and vertical field of view in degrees."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 40.0

    def rays(self, width: int, height: int, name: str = "primary",
             jitter: np.ndarray | None = None) -> Rays:
        """Unit-direction primary rays through the pixel centres, row 0 at the top; with
        ``jitter`` ((H*W, 2) in [0, 1), row-major), through that point of each pixel instead
        ((0.5, 0.5) is the centre)."""
        if width < 1 or height < 1:
            raise ValueError(f"camera: width and height must be >= 1, got {width}x{height}")
        eye = np.asarray(self.eye, np.float64)
        fwd = np.asarray(self.target, np.float64) - eye
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, np.asarray(self.up, np.float64))
        if np.linalg.norm(right) == 0:
            raise ValueError("camera: up is parallel to the view direction")
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        half = np.tan(np.radians(self.fov_deg) / 2)
        aspect = width / height
        xs = ((np.arange(width) + 0.5) / width * 2 - 1) * half * aspect
        ys = (1 - (np.arange(height) + 0.5) / height * 2) * half
        X, Y = (a.reshape(-1) for a in np.meshgrid(xs, ys))
        if jitter is not None:
            j = np.asarray(jitter, np.float64)
            if j.shape != (width * height, 2):
                raise ValueError(f"jitter: expected shape ({width * height}, 2), got {j.shape}")
            px = 2 * half / height  # pixel size on the image plane at distance 1
            X = X + (j[:, 0] - 0.5) * px
            Y = Y - (j[:, 1] - 0.5) * px
        d = fwd + X[:, None] * right + Y[:, None] * up
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(eye, d.shape)
        return Rays.make(o, d, name=name)

    def as_dict(self) -> dict[str, object]:
        """Plain-data form, for scene metadata."""
        return {"eye": list(self.eye), "target": list(self.target), "up": list(self.up),
                "fov_deg": self.fov_deg}
