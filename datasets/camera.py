"""A pinhole camera and the primary rays it shoots (one per pixel centre, row-major)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .rays import Rays
from .validation import Point, check_number

# Up direction of a Camera that is given none: +z, as the built-in scenes' cameras have it
# (icosphere, icosphere-smooth, bumpy, pottery, terrain, texture-plane). Mesh files (the
# ``mesh`` scene, the bunny) are modelled y up and framed with up = +y.
DEFAULT_UP = (0.0, 0.0, 1.0)
DEFAULT_FOV_DEG = 40.0


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: ``db.Camera(eye, target, up=(0, 0, 1), fov_deg=40)``.

    ``eye`` is the camera's position and ``target`` the point at the centre of the image, in
    scene units; ``up`` is the direction that appears upwards in the image (any length, not
    parallel to ``target - eye``; default +z, as the built-in scenes' cameras, whose ``up``
    is +z except for mesh files and the bunny, framed +y up); ``fov_deg`` is the *vertical*
    field of view in degrees, in (0, 180); the horizontal one follows from the image's
    aspect ratio. A scene's camera is ``scene.meta["camera"]``, a dict of these four fields
    (``Camera(**scene.meta["camera"])``); ``dispbench render --eye --target --up --fov``
    replaces its fields. Invalid fields are refused with a ValueError naming the field.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = DEFAULT_UP
    fov_deg: float = DEFAULT_FOV_DEG

    def __post_init__(self) -> None:
        # Checked, not converted: a scene's meta holds the fields as given, and its key
        # (hence its cached references) hashes them.
        eye, tgt, up = (np.asarray(Point()(f"camera.{k}", getattr(self, k)))
                        for k in ("eye", "target", "up"))
        fov = check_number("camera.fov_deg", self.fov_deg)
        if not 0 < fov < 180:
            raise ValueError(f"camera.fov_deg: must be in (0, 180) degrees, got {fov:g}")
        fwd = tgt - eye
        if not np.any(fwd):
            raise ValueError(f"camera: eye and target are the same point {eye.tolist()}")
        if not np.any(up):
            raise ValueError("camera.up: has zero length")
        c = np.cross(fwd / np.abs(fwd).max(), up / np.abs(up).max())
        if np.linalg.norm(c) <= 1e-12:
            raise ValueError(f"camera.up: {up.tolist()} is parallel to the view direction "
                             f"(target - eye = {fwd.tolist()})")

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

    @classmethod
    def fit_sphere(cls, centre: Any, radius: float, view_dir: Any, up: Any = DEFAULT_UP,
                   fov_deg: float = DEFAULT_FOV_DEG, aspect: float = 1.0) -> Camera:
        """A camera looking along ``view_dir`` at ``centre``, just far enough back that the
        sphere (``centre``, ``radius``) fits the view: inside the vertical field of view
        and, for an image ``aspect`` = width / height below 1, the horizontal one."""
        c = np.asarray(centre, np.float64)
        r = check_number("radius", radius, positive=True)
        d = np.asarray(view_dir, np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.any(d):
            raise ValueError(f"view_dir: expected a non-zero finite 3-vector, got {view_dir!r}")
        d = d / np.linalg.norm(d)
        half = math.radians(check_number("fov_deg", fov_deg, positive=True)) / 2
        # The narrower half-angle of the view (horizontal when the image is portrait).
        half = min(half, math.atan(math.tan(half) * min(1.0, float(aspect))))
        eye = c - (r / math.sin(half)) * d
        return cls(tuple(float(x) for x in eye), tuple(float(x) for x in c),
                   tuple(float(x) for x in up), float(fov_deg))

