"""Ground-truth renderer: the glove, its caps and the palm marker, ray cast with a z-buffer.

The scene, in the palm (marker) frame of docs/conventions.md:

- **Palm**: a rounded slab, the points within ``r`` of a rectangle on the mid-plane
  ``z = -r``: a flat top at ``z = 0`` (the palm's surface), a flat back, and sides that are
  capsules of radius ``r`` along the rectangle's edges, so a turned palm shows a rounded
  cloth edge rather than paper. ``r`` is the depth of the fingers' joint centres below the
  skin; the outline is ``palm_size_mm`` wide and runs from ``r`` below the wrist crease to
  ``palm_size_mm[1]`` above it.
- **Marker**: ``cv2.aruco.generateImageMarker(..., borderBits=1)``, its black square exactly
  ``size_mm``, on white paper with a quiet zone of a quarter of the marker, printed on the
  plane ``z = 0`` (where it overhangs the slab near the wrist it is a stiff card).
- **Digits**: capsules of ``radius_mm`` between consecutive joints of
  ``DigitModel.joint_points_palm`` and from the palm to the first joint. Each cap is a
  sphere of ``cap_radius_mm`` centred on the tip, in the glove's cap colour; the distal
  link never hides its own cap (the phalanx sits inside it), so an unoccluded cap's image
  is its whole sphere.
- **Forearm** (optional): a skin-coloured capsule leaving the wrist along ``-y``.

Every surface is ray cast analytically inside its projected bounding box, with per-pixel
rays from ``CameraModel.normalized`` (lens distortion is honoured), and depth tested, so
occlusion is exact and the work is proportional to the surfaces' screen area. Silhouettes
are sampled ``supersample`` times per pixel along each axis, the printed face
``marker_supersample`` times (the grid of ``camera.scaled(k)``), and block-averaged onto
pixel centres; the print itself comes from a prefiltered texture pyramid, so the marker's
edges move continuously with the pose (OpenCV corner refinement sees them where
``camera.project`` puts them). Shading is Lambertian (one distant light plus ambient) on
sRGB values; the background is a cached textured clutter; the sensor adds Gaussian noise.

Then the camera's degradations, each a ``SceneOptions`` field, in the order a camera applies
them: a colour cast (light of one colour temperature under a white balance set for
another), motion blur of the hand along its image motion, defocus blur, sensor noise, and
the encoder's chroma subsampling and JPEG quantisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist
from typing import Literal

import cv2
import numpy as np

from imageglove.camera import CameraModel
from imageglove.colorspace import hue_distance_deg, linear_to_srgb, srgb_to_linear
from imageglove.errors import InputError
from imageglove.geometry import apply_transform, is_rigid_transform
from imageglove.glove import GloveProfile

# Surface ids in the id buffer (uint8).
_BACKGROUND = 0
_PALM_TOP = 1
_CLOTH = 2
_SKIN = 3
_CAP0 = 4  # caps are _CAP0 + digit index

#: Surface colours, sRGB: glove cloth (light grey), printing paper, printer ink, forearm.
CLOTH_RGB = (186, 186, 180)
PAPER_RGB = (242, 242, 238)
INK_RGB = (28, 28, 30)
SKIN_RGB = (222, 172, 140)

#: Quiet zone of white paper around the printed marker, as a fraction of its side.
QUIET_ZONE_RATIO = 0.25
#: Least resolution of the palm texture's finest level, texels per mm: finer than a
#: sample of the default camera at 4 samples per pixel and 25 cm (rounded up so that the
#: marker's cells are whole texels at every level).
TEXELS_PER_MM = 10.0
#: Levels of the prefiltered palm texture (texels 0.08 to 1.3 mm).
TEXTURE_LEVELS = 5
#: Forearm radius as a fraction of the palm's width, and length as a fraction of the hand.
FOREARM_RADIUS_RATIO = 0.28
FOREARM_LENGTH_RATIO = 0.8
#: Nearest depth a surface may have, mm.
_NEAR_MM = 1.0


#: Chroma resolutions an encoder may keep: full (4:4:4), half horizontally (4:2:2), half
#: both ways (4:2:0, what JPEG files, H.264 and most webcam streams use).
ChromaSubsampling = Literal["4:4:4", "4:2:2", "4:2:0"]
CHROMA_SUBSAMPLING: tuple[str, ...] = ("4:4:4", "4:2:2", "4:2:0")
#: Colour temperatures (K) that the Planckian-locus approximation covers.
COLOR_TEMPERATURE_RANGE_K = (1667.0, 25000.0)


@dataclass(frozen=True, kw_only=True)
class SceneOptions:
    """How a scene is lit, sampled and degraded.

    Parameters
    ----------
    noise_sigma : float, grey levels
        Standard deviation of the additive Gaussian sensor noise (per channel).
    blur_px : float, pixels
        Standard deviation of a Gaussian blur applied before the noise (defocus, mild motion
        blur); 0 disables it.
    brightness : float
        Exposure gain applied to every surface and the background.
    color_temperature_k, white_balance_k : float, kelvin, 1667–25000
        The light's colour temperature and the one the camera's white balance is set for.
        When they differ every pixel gets the cast of a black body at ``color_temperature_k``
        seen through a white balance for ``white_balance_k`` (per-channel gains in linear
        light, von Kries, normalised to keep the luminance of white): below the white
        balance warm (orange), above it cool (blue). Equal (the default): no cast.
    motion_blur_px : float, pixels
        Length of a line kernel that smears the hand (not the static background) along its
        image motion, which ``GloveRenderer.render`` takes as ``motion_px``; 0 disables it.
        A fixed length, the look of a slow shutter, not a physical exposure.
    clutter : bool
        Draw random textured shapes on the background; otherwise a plain gradient.
    cap_colored_clutter : float in [0, 1]
        Probability that one clutter shape may take any colour, even one close to a cap's;
        the other shapes avoid saturated colours near the five cap hues.
    forearm : bool
        Draw a forearm leaving the wrist.
    supersample : int
        Samples per pixel along each axis for silhouettes and occlusion edges (2: smooth
        edges; 1: faster, hard edges).
    marker_supersample : int
        Samples per pixel along each axis for the palm's printed face; a multiple of
        ``supersample``. With 4 the marker's edges sit within a hundredth of a pixel of
        their projection (before noise).
    light_camera : (3,) float, camera frame
        Direction toward the distant light (normalised on use); default: above, left of and
        behind the camera.
    ambient : float in [0, 1]
        Shade of a surface facing away from the light; a surface facing it gets 1.
    chroma_subsample : ``"4:4:4"``, ``"4:2:2"`` or ``"4:2:0"``
        Chroma resolution of the encoded frame, applied after the noise: the frame goes to
        YCrCb (BT.601, OpenCV's), Cr and Cb are averaged over 2×1 (4:2:2) or 2×2 (4:2:0)
        pixel blocks and scaled back up bilinearly as a decoder does; luma is untouched.
    jpeg_quality : int in [1, 100] or None
        JPEG-encode and decode the frame (libjpeg, baseline, this quality) after the chroma
        subsampling; the JPEG itself keeps full chroma (4:4:4), so its only effect is the
        quantisation of 8×8 DCT blocks. None (the default): no compression.
    """

    noise_sigma: float = 2.0
    blur_px: float = 0.0
    brightness: float = 1.0
    color_temperature_k: float = 5500.0
    white_balance_k: float = 5500.0
    motion_blur_px: float = 0.0
    clutter: bool = True
    cap_colored_clutter: float = 0.01
    forearm: bool = True
    supersample: int = 2
    marker_supersample: int = 4
    light_camera: tuple[float, float, float] = (-0.35, -0.55, -0.75)
    ambient: float = 0.4
    chroma_subsample: ChromaSubsampling = "4:4:4"
    jpeg_quality: int | None = None

    def __post_init__(self) -> None:
        def require(ok: bool, message: str) -> None:
            if not ok:
                raise InputError(f"SceneOptions: {message}")

        def finite(value: object) -> bool:
            return (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            )

        require(self.noise_sigma >= 0, f"noise_sigma must be >= 0, got {self.noise_sigma}")
        require(self.blur_px >= 0, f"blur_px must be >= 0, got {self.blur_px}")
        require(self.brightness > 0, f"brightness must be > 0, got {self.brightness}")
        lo, hi = COLOR_TEMPERATURE_RANGE_K
        for name in ("color_temperature_k", "white_balance_k"):
            value = getattr(self, name)
            require(
                finite(value) and lo <= value <= hi,
                f"{name} must be a number of kelvin in [{lo:g}, {hi:g}], got {value!r}",
            )
        require(
            finite(self.motion_blur_px) and 0 <= self.motion_blur_px <= 100,
            f"motion_blur_px must be in [0, 100] pixels, got {self.motion_blur_px!r}",
        )
        require(
            0 <= self.cap_colored_clutter <= 1,
            f"cap_colored_clutter must be in [0, 1], got {self.cap_colored_clutter}",
        )
        require(
            isinstance(self.supersample, int) and self.supersample >= 1,
            f"supersample must be a positive integer, got {self.supersample!r}",
        )
        require(
            isinstance(self.marker_supersample, int)
            and self.marker_supersample % self.supersample == 0
            and self.marker_supersample >= self.supersample,
            f"marker_supersample must be a multiple of supersample ({self.supersample}), "
            f"got {self.marker_supersample!r}",
        )
        require(0 <= self.ambient <= 1, f"ambient must be in [0, 1], got {self.ambient}")
        require(
            np.shape(self.light_camera) == (3,) and bool(np.any(self.light_camera)),
            f"light_camera must be a non-zero 3-vector, got {self.light_camera!r}",
        )
        require(
            self.chroma_subsample in CHROMA_SUBSAMPLING,
            f"chroma_subsample must be one of {', '.join(CHROMA_SUBSAMPLING)}, "
            f"got {self.chroma_subsample!r}",
        )
        require(
            self.jpeg_quality is None
            or (
                isinstance(self.jpeg_quality, int)
                and not isinstance(self.jpeg_quality, bool)
                and 1 <= self.jpeg_quality <= 100
            ),
            f"jpeg_quality must be a whole number in [1, 100] or None, got {self.jpeg_quality!r}",
        )


@dataclass(frozen=True)
class FrameTruth:
    """What a rendered frame shows, exactly.

    Parameters
    ----------
    T_camera_palm : (4, 4) float64, mm; the palm (marker) frame in the camera frame
    angles_rad : (5, 4) float64, radians; anatomical, ``DIGITS`` × chain order
    joints_camera : (5, 4, 3) float64, mm, camera frame; [joint 1, joint 2, joint 3, tip]
    tips_camera : (5, 3) float64, mm, camera frame; the cap centres
    tips_px : (5, 2) float64, pixels; ``camera.project(tips_camera)``
    cap_visible_fraction : (5,) float64 in [0, 1]
        Visible cap area over the area the cap would cover unoccluded (including any part
        the image border cuts off).
    cap_visible_px : (5,) int64, pixels; visible cap area
    marker_visible_fraction : float in [0, 1]
        Fraction of the marker's area (its black border included) that is unoccluded, in
        view and front-facing.
    """

    T_camera_palm: np.ndarray
    angles_rad: np.ndarray
    joints_camera: np.ndarray
    tips_camera: np.ndarray
    tips_px: np.ndarray
    cap_visible_fraction: np.ndarray
    cap_visible_px: np.ndarray
    marker_visible_fraction: float

    def __post_init__(self) -> None:
        shapes = {
            "T_camera_palm": (4, 4),
            "angles_rad": (5, 4),
            "joints_camera": (5, 4, 3),
            "tips_camera": (5, 3),
            "tips_px": (5, 2),
            "cap_visible_fraction": (5,),
            "cap_visible_px": (5,),
        }
        for name, shape in shapes.items():
            value = np.array(
                getattr(self, name), dtype=np.int64 if name == "cap_visible_px" else np.float64
            )
            if value.shape != shape:
                raise InputError(f"FrameTruth.{name} must have shape {shape}, got {value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "marker_visible_fraction", float(self.marker_visible_fraction))


@dataclass(frozen=True)
class RenderedFrame:
    """One synthetic camera frame and its truth; ``image_bgr`` is (H, W, 3) uint8."""

    image_bgr: np.ndarray
    truth: FrameTruth


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class _PalmGeometry:
    """The palm slab, paper and forearm of one glove, palm frame, mm.

    ``half_width`` and ``y_range`` bound the slab's flat top (the rectangle whose
    ``rim``-neighbourhood is the slab); ``paper_half`` is half the paper's side.
    """

    half_width: float
    y_range: tuple[float, float]
    rim: float
    paper_half: float
    marker_half: float
    forearm_mm: np.ndarray  # (2, 3) axis end points
    forearm_radius: float

    @classmethod
    def of(cls, glove: GloveProfile) -> _PalmGeometry:
        width, length = glove.palm_size_mm
        depths = [-d.T_palm_base[2, 3] for d in glove.hand.digits[1:]]
        rim = float(np.clip(np.median(depths), 4.0, 20.0))
        wrist_y = float(glove.wrist_palm_mm[1])
        half_width = width / 2.0 - rim
        y_range = (wrist_y, wrist_y + length - rim)
        if half_width <= 0 or y_range[1] <= y_range[0]:
            raise InputError(
                f"palm_size_mm {glove.palm_size_mm} is too small for a palm "
                f"{2 * rim:.0f} mm thick; check the glove profile"
            )
        radius = FOREARM_RADIUS_RATIO * width
        start_y = wrist_y - rim - radius  # its rounded end stops at the palm's outline
        forearm = np.array(
            [
                [0.0, start_y, -rim],
                [0.0, start_y - FOREARM_LENGTH_RATIO * glove.hand_length_mm, -rim],
            ]
        )
        marker_half = glove.marker.size_mm / 2.0
        return cls(
            half_width=half_width,
            y_range=y_range,
            rim=rim,
            paper_half=marker_half * (1.0 + 2.0 * QUIET_ZONE_RATIO),
            marker_half=marker_half,
            forearm_mm=forearm,
            forearm_radius=radius,
        )

    def face_bounds(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) mm of the top face: the flat top and the paper."""
        x = max(self.half_width, self.paper_half)
        return (
            -x,
            x,
            min(self.y_range[0], -self.paper_half),
            max(self.y_range[1], self.paper_half),
        )

    def rim_corners(self) -> np.ndarray:
        """(4, 3) mm: corners of the rectangle on the mid-plane whose edges are the axes of
        the slab's rounded sides."""
        a, (y0, y1), z = self.half_width, self.y_range, -self.rim
        return np.array([[-a, y0, z], [a, y0, z], [a, y1, z], [-a, y1, z]])

    def in_face(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether palm-plane points (mm) lie on the top face (flat top or paper)."""
        flat = (np.abs(x) <= self.half_width) & (y >= self.y_range[0]) & (y <= self.y_range[1])
        return flat | ((np.abs(x) <= self.paper_half) & (np.abs(y) <= self.paper_half))

    def in_flat(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (np.abs(x) <= self.half_width) & (y >= self.y_range[0]) & (y <= self.y_range[1])


@dataclass(frozen=True)
class _Primitives:
    """The glove's open cylinders and spheres in the camera frame, mm, with surface ids.

    A capsule is a cylinder plus spheres at its ends; consecutive links share their joint
    sphere, so each is cast once. The last five spheres are the caps, in ``DIGITS`` order.
    """

    cylinders: np.ndarray  # (N, 2, 3) axis ends
    cylinder_radii: np.ndarray  # (N,)
    cylinder_ids: np.ndarray  # (N,) uint8
    cylinder_caps: np.ndarray  # (N,) the digit whose cap ends this (distal) link, or -1
    spheres: np.ndarray  # (M, 3) centres
    sphere_radii: np.ndarray  # (M,)
    sphere_ids: np.ndarray  # (M,) uint8


def _hand_primitives(
    glove: GloveProfile,
    palm: _PalmGeometry,
    T_camera_palm: np.ndarray,
    joints_palm: np.ndarray,
    *,
    forearm: bool,
) -> _Primitives:
    """Every cylinder and sphere of the glove for one pose, in the camera frame.

    Parameters
    ----------
    glove, palm : the glove and its palm geometry
    T_camera_palm : (4, 4) mm
    joints_palm : (5, 4, 3) mm, palm frame; ``HandModel.joint_points_palm``
    forearm : include the forearm
    """
    rim = palm.rim_corners()
    cyl = [np.stack([rim, np.roll(rim, -1, axis=0)], axis=1)]
    cyl_r, cyl_id, cyl_cap = [np.full(4, palm.rim)], [np.full(4, _CLOTH)], [np.full(4, -1)]
    sph, sph_r, sph_id = [rim], [np.full(4, palm.rim)], [np.full(4, _CLOTH)]
    if forearm:
        cyl.append(palm.forearm_mm[None])
        cyl_r.append(np.array([palm.forearm_radius]))
        cyl_id.append(np.array([_SKIN]))
        cyl_cap.append(np.array([-1]))
        sph.append(palm.forearm_mm)
        sph_r.append(np.full(2, palm.forearm_radius))
        sph_id.append(np.full(2, _SKIN))
    for i, (digit, joints) in enumerate(zip(glove.hand.digits, joints_palm, strict=True)):
        anchor = _nearest_on_mid_plane(palm, joints[0])
        chain = joints if np.linalg.norm(joints[0] - anchor) < 1e-3 else np.vstack([anchor, joints])
        n = len(chain) - 1
        cyl.append(np.stack([chain[:-1], chain[1:]], axis=1))
        cyl_r.append(np.full(n, digit.radius_mm))
        cyl_id.append(np.full(n, _CLOTH))
        cyl_cap.append(np.r_[np.full(n - 1, -1), i])
        ends = chain[:-1] if digit.cap_radius_mm >= digit.radius_mm else chain  # cap closes it
        sph.append(ends)
        sph_r.append(np.full(len(ends), digit.radius_mm))
        sph_id.append(np.full(len(ends), _CLOTH))
    sph.append(joints_palm[:, 3])
    sph_r.append(np.array([d.cap_radius_mm for d in glove.hand.digits]))
    sph_id.append(_CAP0 + np.arange(len(glove.hand.digits)))
    return _Primitives(
        cylinders=apply_transform(T_camera_palm, np.concatenate(cyl)),
        cylinder_radii=np.concatenate(cyl_r),
        cylinder_ids=np.concatenate(cyl_id).astype(np.uint8),
        cylinder_caps=np.concatenate(cyl_cap),
        spheres=apply_transform(T_camera_palm, np.concatenate(sph)),
        sphere_radii=np.concatenate(sph_r),
        sphere_ids=np.concatenate(sph_id).astype(np.uint8),
    )


def _nearest_on_mid_plane(palm: _PalmGeometry, point: np.ndarray) -> np.ndarray:
    """Nearest point to ``point`` (palm frame) of the rectangle the palm slab is built on:
    where a digit's first link leaves the palm."""
    x = np.clip(point[0], -palm.half_width, palm.half_width)
    y = np.clip(point[1], *palm.y_range)
    return np.array([x, y, -palm.rim])


# --------------------------------------------------------------------------- ray grids


class _RayGrid:
    """Normalised image coordinates ``(x/z, y/z)`` of pixel centres, at any supersampling.

    The coarse grid comes from ``CameraModel.normalized`` with a one-pixel border; finer
    grids (those of ``camera.scaled(k)``) are its bilinear upsampling, which samples at
    ``(j + 0.5)/k - 0.5``: exact without distortion, within 1e-4 px with it.
    """

    def __init__(self, camera: CameraModel) -> None:
        u = np.arange(-1, camera.width + 1, dtype=np.float64)
        v = np.arange(-1, camera.height + 1, dtype=np.float64)
        uu, vv = np.meshgrid(u, v)
        xy = camera.normalized(np.column_stack([uu.ravel(), vv.ravel()]))
        self._padded = xy.reshape(len(v), len(u), 2).astype(np.float32)

    def tile(self, k: int, rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
        """(h, w, 2) float32: normalised coordinates of fine pixels ``rows × cols`` (half-open
        ranges) of the camera sampled ``k`` times finer."""
        (r0, r1), (c0, c1) = rows, cols
        if k == 1:
            return self._padded[r0 + 1 : r1 + 1, c0 + 1 : c1 + 1]
        # Coarse rows a-1 .. b (padded a .. b+1) hold every fine row's neighbours.
        a, b = r0 // k, -(-r1 // k)
        p, q = c0 // k, -(-c1 // k)
        block = self._padded[a : b + 2, p : q + 2]
        fine = cv2.resize(
            block, (block.shape[1] * k, block.shape[0] * k), interpolation=cv2.INTER_LINEAR
        )
        return fine[r0 - (a - 1) * k : r1 - (a - 1) * k, c0 - (p - 1) * k : c1 - (p - 1) * k]


@dataclass(frozen=True)
class _Rays:
    """Per-sample ray data at one sampling level: direction ``(x, y, 1)``, its squared
    length ``dd`` and its dot product ``dl`` with the light direction. (H, W) float32."""

    x: np.ndarray
    y: np.ndarray
    dd: np.ndarray
    dl: np.ndarray

    @classmethod
    def of(cls, xy: np.ndarray, light: np.ndarray) -> _Rays:
        x, y = np.ascontiguousarray(xy[..., 0]), np.ascontiguousarray(xy[..., 1])
        return cls(
            x=x,
            y=y,
            dd=x * x + y * y + 1.0,
            dl=(x * light[0] + y * light[1] + light[2]).astype(np.float32),
        )

    def window(self, rows: slice, cols: slice) -> _Rays:
        return _Rays(
            self.x[rows, cols], self.y[rows, cols], self.dd[rows, cols], self.dl[rows, cols]
        )


# --------------------------------------------------------------------------- ray casting


def _sphere_depth(
    rays: _Rays, centre: np.ndarray, radius: float, light: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depth where each ray first meets a sphere, and the light's cosine there.

    Parameters
    ----------
    rays : rays of a window, shape (h, w)
    centre : (3,) mm, camera frame
    radius : mm
    light : (3,) unit vector toward the light, camera frame

    Returns
    -------
    depth : (h, w) float32, mm (camera z); inf where the ray misses
    cos_light : (h, w) float32; outward normal · light (meaningless where the ray misses)
    """
    cx, cy, cz = centre.tolist()
    dc = rays.x * cx + rays.y * cy + cz  # ray · centre
    h = dc * dc - rays.dd * (cx * cx + cy * cy + cz * cz - radius * radius)
    t = (dc - np.sqrt(np.maximum(h, 0.0))) / rays.dd
    cos_light = (t * rays.dl - float(centre @ light)) / radius
    t[(h < 0) | (t <= _NEAR_MM)] = np.inf
    return t, cos_light


def _hide_under_cap(
    rays: _Rays, depth: np.ndarray, tip: np.ndarray, cap_radius: float, light: np.ndarray
) -> None:
    """Hide a distal link's samples wherever the ray meets its cap: the distal phalanx sits
    inside the cap (a thimble wider than the finger), so the camera sees the cap there
    even where the link's capsule would bulge in front of the sphere. ``depth`` (h, w) is
    updated in place."""
    depth[_sphere_depth(rays, tip, cap_radius, light)[0] < np.inf] = np.inf


def _cylinder_depth(
    rays: _Rays, a: np.ndarray, b: np.ndarray, radius: float, light: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depth where each ray first meets the open cylinder a–b, and the light's cosine there.

    Parameters
    ----------
    rays : rays of a window, shape (h, w)
    a, b : (3,) mm, camera frame; the axis ends
    radius : mm
    light : (3,) unit vector toward the light, camera frame

    Returns
    -------
    depth : (h, w) float32, mm; inf where the ray misses
    cos_light : (h, w) float32; outward normal · light (meaningless where the ray misses)
    """
    ba = b - a
    baba, aba, aa = float(ba @ ba), float(a @ ba), float(a @ a)
    ax, ay, az = a.tolist()
    bax, bay, baz = ba.tolist()
    da = rays.x * ax + rays.y * ay + az  # ray · a
    dba = rays.x * bax + rays.y * bay + baz  # ray · (b - a)
    # |(t·ray - a) × (b - a)|² = r² |b - a|²  <=>  k2 t² + 2 k1 t + k0 = 0
    k2 = np.maximum(baba * rays.dd - dba * dba, np.float32(1e-9))
    k1 = aba * dba - baba * da
    h = k1 * k1 - k2 * (baba * (aa - radius * radius) - aba * aba)
    t = (-k1 - np.sqrt(np.maximum(h, 0.0))) / k2
    along = (t * dba - aba) / baba  # where the hit projects on the axis, 0 at a, 1 at b
    cos_light = (t * rays.dl - float(a @ light) - along * float(ba @ light)) / radius
    t[(h < 0) | (along <= 0) | (along >= 1) | (t <= _NEAR_MM)] = np.inf
    return t, cos_light


def _plane_window(
    x: np.ndarray, y: np.ndarray, H_plane_norm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays ``(x, y, 1)`` meet a plane: depth and the plane's own 2-D coordinates.

    Parameters
    ----------
    x, y : (h, w) float32, normalised image coordinates
    H_plane_norm : (3, 3); maps a ray ``(x, y, 1)`` to ``(X, Y, 1) / depth``, e.g.
        ``inv([e1 e2 o])`` for a plane with axes e1, e2 and origin o in the camera frame,
        optionally followed by an affine map of (X, Y)

    Returns
    -------
    depth : (h, w) float32, mm; inf where the plane is behind the camera
    X, Y : (h, w) float32, the plane's coordinates; -1e6 where it is behind the camera
    """
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = H_plane_norm.tolist()
    w = x * h20 + y * h21 + h22
    ahead = w > 1e-7
    inv_w = np.divide(1.0, w, out=np.zeros_like(w), where=ahead)
    X = (x * h00 + y * h01 + h02) * inv_w
    Y = (x * h10 + y * h11 + h12) * inv_w
    X[~ahead] = Y[~ahead] = -1e6
    inv_w[~ahead] = np.inf
    return inv_w, X, Y


def _plane_homography(T_camera_plane: np.ndarray) -> np.ndarray:
    """``inv([e1 e2 o])``: rays ``(x, y, 1)`` to ``(X, Y, 1) / depth`` on the plane z = 0
    of the frame ``T_camera_plane``."""
    return np.linalg.inv(T_camera_plane[:3, [0, 1, 3]])


def _footprint_mm(
    H_plane_norm: np.ndarray, point_camera: np.ndarray, camera: CameraModel, k: int
) -> float:
    """Largest distance (mm) on a plane between neighbouring samples, ``k`` per pixel,
    around the image of ``point_camera`` (a point of the plane, camera frame).

    The Jacobian of ``(X, Y) = (H₀·p, H₁·p) / H₂·p`` at ``p = (x, y, 1)``, scaled to one
    sample, and its largest singular value (lens distortion's local scale is ignored).
    """
    p = np.array([point_camera[0] / point_camera[2], point_camera[1] / point_camera[2], 1.0])
    w = H_plane_norm[2] @ p
    XY = H_plane_norm[:2] @ p / w
    J = (H_plane_norm[:2, :2] - np.outer(XY, H_plane_norm[2, :2])) / w
    J = J / (k * np.array([camera.fx, camera.fy]))
    return float(np.linalg.svd(J, compute_uv=False)[0])


def _shade(cos_light: np.ndarray | float, ambient: float) -> np.ndarray | float:
    """Lambert: ``ambient`` facing away from the light, 1 facing it."""
    return ambient + (1.0 - ambient) * np.maximum(cos_light, 0.0)


class _ZBuffer:
    """Depth, surface id and shade of the samples of one tile (rows × cols, half-open)."""

    def __init__(self, rows: tuple[int, int], cols: tuple[int, int]) -> None:
        self.r0, self.c0 = rows[0], cols[0]
        shape = (rows[1] - rows[0], cols[1] - cols[0])
        self.depth = np.full(shape, np.inf, dtype=np.float32)
        self.ids = np.zeros(shape, dtype=np.uint8)
        self.shade = np.ones(shape, dtype=np.float32)

    def local(self, box: np.ndarray) -> tuple[slice, slice]:
        """The tile's window of an image box ``[r0, r1, c0, c1]`` inside the tile."""
        return (
            slice(box[0] - self.r0, box[1] - self.r0),
            slice(box[2] - self.c0, box[3] - self.c0),
        )

    def draw(
        self, box: np.ndarray, depth: np.ndarray, shade: np.ndarray | float, surface: int
    ) -> None:
        """Depth test samples of one surface over ``box`` and keep the nearer ones."""
        window = self.local(box)
        nearer = depth < self.depth[window]
        np.copyto(self.depth[window], depth, where=nearer)
        np.copyto(self.ids[window], surface, where=nearer)
        np.copyto(self.shade[window], shade, where=nearer)


# --------------------------------------------------------------------------- projections


def _boxes(camera: CameraModel, points: np.ndarray) -> np.ndarray:
    """Pixel boxes ``[r0, r1, c0, c1]`` (half-open, not clipped) around point groups.

    Parameters
    ----------
    camera : the sampling camera
    points : (P, M, 3) mm, camera frame; M points whose projections bound each primitive

    Returns
    -------
    (P, 4) int64; a group with a point behind the camera gets the whole image, a group
    wholly behind it an empty box. One pixel of margin on each side absorbs rounding and
    the bending of straight edges by lens distortion.
    """
    P, M, _ = points.shape
    ahead = points[..., 2] > _NEAR_MM
    safe = np.where(ahead[..., None], points, np.array([0.0, 0.0, 1.0]))
    uv = camera.project(safe.reshape(-1, 3)).reshape(P, M, 2)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    boxes = np.column_stack(
        [
            np.floor(lo[:, 1]) - 1,
            np.ceil(hi[:, 1]) + 2,
            np.floor(lo[:, 0]) - 1,
            np.ceil(hi[:, 0]) + 2,
        ]
    ).astype(np.int64)
    boxes[~ahead.all(axis=1)] = (0, camera.height, 0, camera.width)
    boxes[~ahead.any(axis=1)] = (0, 0, 0, 0)
    return boxes


def _clip_boxes(boxes: np.ndarray, height: int, width: int) -> np.ndarray:
    out = boxes.copy()
    out[:, :2] = np.clip(out[:, :2], 0, height)
    out[:, 2:] = np.clip(out[:, 2:], 0, width)
    return out


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N, 8, 3): the corners of axis-aligned boxes ``lo``–``hi`` (N, 3)."""
    pick = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)
    return np.where(pick[None], hi[:, None, :], lo[:, None, :])


def _rect_outline(x_lo: float, x_hi: float, y_lo: float, y_hi: float, z: float) -> np.ndarray:
    """(8, 3): corners and edge midpoints of a rectangle on the plane ``z``."""
    xm, ym = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
    xs = [x_lo, xm, x_hi, x_hi, x_hi, xm, x_lo, x_lo]
    ys = [y_lo, y_lo, y_lo, ym, y_hi, y_hi, y_hi, ym]
    return np.column_stack([xs, ys, np.full(8, z)])


def _polygon_area(uv: np.ndarray) -> float:
    """Area of a closed polygon (N, 2) by the shoelace formula."""
    u, v = uv[:, 0], uv[:, 1]
    return 0.5 * abs(float(u @ np.roll(v, -1) - v @ np.roll(u, -1)))


def _sphere_area_px(
    camera: CameraModel, centre: np.ndarray, radius: float, samples: int = 256
) -> float:
    """Image area (pixels², unbounded image) of a sphere's silhouette.

    The silhouette is the projection of the circle where rays from the camera graze the
    sphere: centre ``c (1 - r²/|c|²)``, radius ``r √(1 - r²/|c|²)``, perpendicular to c.
    """
    d2 = float(centre @ centre)
    if centre[2] <= radius or d2 <= radius * radius:
        return 0.0
    axis = centre / np.sqrt(d2)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    rho = radius * np.sqrt(1.0 - radius * radius / d2)
    phi = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    rim = centre * (1.0 - radius * radius / d2) + rho * (
        np.outer(np.cos(phi), e1) + np.outer(np.sin(phi), e2)
    )
    # A regular polygon of n sides has sin(2π/n)/(2π/n) of its circle's area.
    w = 2.0 * np.pi / samples
    return _polygon_area(camera.project(rim)) * w / np.sin(w)


def _square_area_px(
    camera: CameraModel, T_camera_palm: np.ndarray, half: float, samples: int = 64
) -> float:
    """Image area (pixels², unbounded image) of the square of side ``2 half`` centred on
    the palm origin in the plane z = 0; 0 if any of it is behind the camera."""
    s = np.linspace(-half, half, samples, endpoint=False)
    edges = [
        np.column_stack([s, np.full(samples, half)]),
        np.column_stack([np.full(samples, half), -s]),
        np.column_stack([-s, np.full(samples, -half)]),
        np.column_stack([np.full(samples, -half), s]),
    ]
    square = np.column_stack([np.concatenate(edges), np.zeros(4 * samples)])
    points = apply_transform(T_camera_palm, square)
    if np.any(points[:, 2] <= _NEAR_MM):
        return 0.0
    return _polygon_area(camera.project(points))


# --------------------------------------------------------------------------- textures


@dataclass(frozen=True)
class _FaceTexture:
    """The palm's printed face as a pyramid of prefiltered uint8 BGR textures.

    Level ``l`` has ``texels_per_mm / 2**l`` texels per mm and is blurred by a Gaussian of
    one of its texels. A frame samples the level whose texel is just below its sample
    spacing, so every sample integrates the print over about its own footprint and the
    marker's edges move continuously with the pose (point samples of a sharp print would
    snap them to the sample grid: up to 1/(2k) px with k samples per pixel). The marker's
    black square lies on texel edges at every level.

    ``origin_mm`` is the texture's top-left corner ``(x, y)`` on the face, mm;
    ``marker_cols`` / ``marker_rows`` bound the black square in level-0 texel edges.
    """

    levels: tuple[np.ndarray, ...]
    texels_per_mm: float
    origin_mm: tuple[float, float]
    marker_cols: tuple[int, int]
    marker_rows: tuple[int, int]

    def A_tex_face(self, level: int) -> np.ndarray:
        """(3, 3): face points ``(X, Y, 1)`` (mm) to level texels ``(col, row, 1)``,
        integers at texel centres (cv2.remap's convention)."""
        tau = self.texels_per_mm / 2**level
        x0, y0 = self.origin_mm
        return np.array([[tau, 0.0, -x0 * tau - 0.5], [0.0, -tau, y0 * tau - 0.5], [0.0, 0.0, 1.0]])

    def level_for(self, spacing_mm: float) -> int:
        """The level whose texel is at most ``spacing_mm`` and more than half of it."""
        level = int(np.floor(np.log2(max(spacing_mm * self.texels_per_mm, 1.0))))
        return min(level, len(self.levels) - 1)


def _face_texture(glove: GloveProfile, palm: _PalmGeometry) -> _FaceTexture:
    """Cloth with the paper and the printed marker, as a prefiltered pyramid."""
    spec = glove.marker
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    cells = dictionary.markerSize + 2
    align = 2 ** (TEXTURE_LEVELS - 1)  # keeps the square on texel edges at every level
    side = cells * align * int(np.ceil(TEXELS_PER_MM * spec.size_mm / (cells * align)))
    tau = side / spec.size_mm  # texels per mm, exactly
    bits = cv2.aruco.generateImageMarker(dictionary, spec.marker_id, side, borderBits=1)
    x_lo, x_hi, y_lo, y_hi = palm.face_bounds()
    h = palm.marker_half

    def margin(mm: float) -> int:
        return align * int(np.ceil(mm * tau / align))

    left, top = margin(-h - x_lo), margin(y_hi - h)
    x0, y0 = -h - left / tau, h + top / tau
    cols, rows = left + side + margin(x_hi - h), top + side + margin(h - y_lo)
    texture = np.empty((rows, cols, 3), dtype=np.uint8)
    texture[:] = CLOTH_RGB[::-1]
    xc = x0 + (np.arange(cols) + 0.5) / tau
    yc = y0 - (np.arange(rows) + 0.5) / tau
    paper = (np.abs(yc)[:, None] <= palm.paper_half) & (np.abs(xc)[None, :] <= palm.paper_half)
    texture[paper] = PAPER_RGB[::-1]
    texture[top : top + side, left : left + side] = np.where(
        bits[..., None] > 127,
        np.array(PAPER_RGB[::-1], dtype=np.uint8),
        np.array(INK_RGB[::-1], dtype=np.uint8),
    )
    levels = []
    for _ in range(TEXTURE_LEVELS):
        levels.append(cv2.GaussianBlur(texture, (0, 0), 1.0, borderType=cv2.BORDER_REPLICATE))
        texture = cv2.resize(
            texture, (texture.shape[1] // 2, texture.shape[0] // 2), interpolation=cv2.INTER_AREA
        )
    return _FaceTexture(tuple(levels), tau, (x0, y0), (left, left + side), (top, top + side))


def _clutter_color(
    rng: np.random.Generator, cap_hues_deg: np.ndarray, *, any_color: bool
) -> tuple[float, float, float]:
    """One clutter colour (BGR, 0–255): skin tones, greys, or colours away from the caps'.

    A saturated colour is kept only if its hue is at least 35° from every cap's hue, unless
    ``any_color``.
    """
    kind = rng.random()
    if any_color:
        rgb = rng.uniform(0, 255, 3)
    elif kind < 0.2:  # skin tones, light to dark
        tone = rng.uniform(0.25, 1.0)
        rgb = np.array([224, 172, 140]) * tone + rng.normal(0, 8, 3)
    elif kind < 0.45:  # greys, slightly tinted
        rgb = rng.uniform(25, 235) + rng.normal(0, 6, 3)
    else:
        while True:
            hsv = np.array([rng.uniform(0, 180), rng.uniform(0, 200), rng.uniform(40, 240)])
            if hsv[1] < 80 or hue_distance_deg(2.0 * hsv[0], cap_hues_deg).min() >= 35:
                break
        rgb = cv2.cvtColor(np.uint8(hsv).reshape(1, 1, 3), cv2.COLOR_HSV2RGB).reshape(3)
    return tuple(float(c) for c in np.clip(rgb, 0, 255)[::-1])  # type: ignore[return-value]


def _background(
    rng: np.random.Generator,
    width: int,
    height: int,
    cap_colors_rgb: np.ndarray,
    *,
    clutter: bool,
    cap_colored: float,
) -> np.ndarray:
    """A room-like background, (height, width, 3) uint8 BGR.

    A smooth, muted colour field with fine grain; with ``clutter``, 30 random shapes
    (discs, ellipses, polygons, rectangles, bars), some striped or speckled.
    """
    coarse = rng.uniform(70.0, 170.0, size=(3, 4, 1)) + rng.normal(0.0, 10.0, size=(3, 4, 3))
    image = cv2.resize(coarse.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)
    image += rng.normal(0.0, 3.0, size=(height, width, 3)).astype(np.float32)
    if clutter:
        caps_hsv = cv2.cvtColor(cap_colors_rgb.reshape(1, 5, 3), cv2.COLOR_RGB2HSV)
        cap_hues = 2.0 * caps_hsv.reshape(5, 3)[:, 0].astype(np.float64)
        for _ in range(30):
            mask = _clutter_shape(rng, width, height)
            x, y, w, h = cv2.boundingRect(mask)
            if w == 0 or h == 0:
                continue
            roi = (slice(y, y + h), slice(x, x + w))
            color = np.array(
                _clutter_color(rng, cap_hues, any_color=bool(rng.random() < cap_colored)),
                dtype=np.float32,
            )
            fill = color * _clutter_texture(rng, x, y, w, h)[..., None]
            alpha = (mask[roi].astype(np.float32) / 255.0)[..., None]
            image[roi] = image[roi] * (1.0 - alpha) + fill * alpha
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def _clutter_shape(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """An anti-aliased mask (height, width) uint8 of one random shape."""
    mask = np.zeros((height, width), dtype=np.uint8)
    centre = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
    size = rng.uniform(0.03, 0.18) * max(width, height)
    kind = rng.integers(5)
    if kind == 0:
        cv2.circle(mask, centre, int(size), 255, -1, cv2.LINE_AA)
    elif kind == 1:
        axes = (int(size), int(size * rng.uniform(0.3, 1.0)))
        cv2.ellipse(mask, centre, axes, rng.uniform(0, 180), 0, 360, 255, -1, cv2.LINE_AA)
    elif kind == 2:
        angles = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(3, 7)))
        radii = size * rng.uniform(0.5, 1.0, len(angles))
        poly = np.column_stack(
            [centre[0] + radii * np.cos(angles), centre[1] + radii * np.sin(angles)]
        )
        cv2.fillPoly(mask, [poly.astype(np.int32)], 255, cv2.LINE_AA)
    elif kind == 3:
        box = cv2.boxPoints((centre, (size * 2, size * rng.uniform(0.4, 1.6)), rng.uniform(0, 90)))
        cv2.fillPoly(mask, [box.astype(np.int32)], 255, cv2.LINE_AA)
    else:
        end = (
            int(centre[0] + rng.uniform(-2, 2) * size),
            int(centre[1] + rng.uniform(-2, 2) * size),
        )
        cv2.line(mask, centre, end, 255, max(2, int(size * 0.15)), cv2.LINE_AA)
    return mask


def _clutter_texture(rng: np.random.Generator, x: int, y: int, w: int, h: int) -> np.ndarray:
    """Brightness modulation (h, w) float32 of a shape at (x, y): plain, striped or
    speckled."""
    pattern = rng.integers(3)
    if pattern == 1:
        theta, period = rng.uniform(0, np.pi), rng.uniform(4, 30)
        yy, xx = np.mgrid[y : y + h, x : x + w].astype(np.float32)
        phase = (xx * np.cos(theta) + yy * np.sin(theta)) * (2 * np.pi / period)
        return (1.0 + 0.2 * np.sin(phase)).astype(np.float32)
    if pattern == 2:
        return rng.uniform(0.8, 1.2, size=(h, w)).astype(np.float32)
    return np.ones((h, w), dtype=np.float32)


# --------------------------------------------------------------------------- renderer


def _checked_transform(T_camera_palm: np.ndarray) -> np.ndarray:
    T = np.asarray(T_camera_palm, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"T_camera_palm must be a finite 4x4 matrix, got shape {T.shape}")
    if not is_rigid_transform(T):
        raise InputError(
            "T_camera_palm must be a rigid transform: orthonormal rotation with "
            "determinant +1 and last row [0, 0, 0, 1]"
        )
    return T


def _checked_angles(angles_rad: np.ndarray) -> np.ndarray:
    a = np.asarray(angles_rad, dtype=np.float64)
    if a.shape != (5, 4) or not np.all(np.isfinite(a)):
        raise InputError(
            f"angles_rad must be finite with shape (5, 4) (digit × joint, "
            f"radians), got shape {a.shape}"
        )
    return a


def _shaded_color_table(glove: GloveProfile, brightness: float) -> np.ndarray:
    """(256 · surfaces, 3) uint8 BGR: row ``id · 256 + level`` is surface ``id`` at shade
    ``level / 255``, times ``brightness``, saturated (the sensor clips after shading)."""
    albedo = np.zeros((_CAP0 + len(glove.hand.digits), 3))
    albedo[_CLOTH] = albedo[_PALM_TOP] = CLOTH_RGB[::-1]
    albedo[_SKIN] = SKIN_RGB[::-1]
    albedo[_CAP0:] = glove.cap_colors_bgr
    shade = np.arange(256) / 255.0
    table = albedo[:, None, :] * shade[None, :, None] * brightness
    return np.clip(np.rint(table), 0, 255).astype(np.uint8).reshape(-1, 3)


# --------------------------------------------------------------------------- camera effects


def planck_xy(temperature_k: float) -> tuple[float, float]:
    """CIE 1931 chromaticity (x, y) of a black body at ``temperature_k`` (1667–25000 K):
    the cubic approximation of the Planckian locus by Kim et al. (2002, US patent
    7,024,034), within 0.001 of the exact locus."""
    T = float(temperature_k)
    lo, hi = COLOR_TEMPERATURE_RANGE_K
    if not lo <= T <= hi:
        raise InputError(f"colour temperature must be in [{lo:g}, {hi:g}] K, got {T:g}")
    if T <= 4000.0:
        x = -0.2661239e9 / T**3 - 0.2343589e6 / T**2 + 0.8776956e3 / T + 0.179910
    else:
        x = -3.0258469e9 / T**3 + 2.1070379e6 / T**2 + 0.2226347e3 / T + 0.240390
    if T <= 2222.0:
        y = -1.1063814 * x**3 - 1.34811020 * x**2 + 2.18555832 * x - 0.20219683
    elif T <= 4000.0:
        y = -0.9549476 * x**3 - 1.37418593 * x**2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x**3 - 5.87338670 * x**2 + 3.75112997 * x - 0.37001483
    return x, y


#: CIE XYZ → linear sRGB (IEC 61966-2-1, D65).
_XYZ_TO_SRGB = np.array(
    [
        [3.2404542, -1.5371385, -0.4985314],
        [-0.9692660, 1.8760108, 0.0415560],
        [0.0556434, -0.2040259, 1.0572252],
    ]
)
#: Luminance weights of linear sRGB.
_SRGB_LUMA = np.array([0.2126, 0.7152, 0.0722])


def white_balance_gains(color_temperature_k: float, white_balance_k: float) -> np.ndarray:
    """(3,) linear-light gains (R, G, B) of a black-body light at ``color_temperature_k``
    under a white balance set for ``white_balance_k``: the ratio of the two lights' linear
    sRGB, scaled so that white keeps its luminance."""

    def rgb(T: float) -> np.ndarray:
        x, y = planck_xy(T)
        v = _XYZ_TO_SRGB @ np.array([x / y, 1.0, (1.0 - x - y) / y])
        return np.maximum(v, 1e-6)

    gains = rgb(color_temperature_k) / rgb(white_balance_k)
    return gains / float(_SRGB_LUMA @ gains)


def _cast_lut(gains_rgb: np.ndarray) -> np.ndarray:
    """A (1, 256, 3) uint8 table for ``cv2.LUT`` on BGR frames: decode sRGB, apply the gains
    in linear light, clip, encode."""
    v = srgb_to_linear(np.arange(256) / 255.0)
    out = linear_to_srgb(np.clip(v[:, None] * np.asarray(gains_rgb)[::-1][None, :], 0.0, 1.0))
    return np.clip(np.rint(out * 255.0), 0, 255).astype(np.uint8).reshape(1, 256, 3)


def _line_kernel(length_px: float, direction: np.ndarray) -> np.ndarray:
    """A normalised (k, k) float32 kernel: a segment of ``length_px`` through the centre
    along ``direction`` (u, v), sampled densely and splatted bilinearly, so sub-pixel
    lengths and any angle are honoured."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    half = int(math.ceil(length_px / 2.0)) + 1
    k = 2 * half + 1
    kernel = np.zeros((k, k), dtype=np.float64)
    steps = np.linspace(-0.5, 0.5, max(16, int(8 * length_px)) + 1) * length_px
    for p in steps:
        u, v = half + p * d[0], half + p * d[1]
        u0, v0 = int(math.floor(u)), int(math.floor(v))
        fu, fv = u - u0, v - v0
        kernel[v0, u0] += (1 - fu) * (1 - fv)
        kernel[v0, u0 + 1] += fu * (1 - fv)
        kernel[v0 + 1, u0] += (1 - fu) * fv
        kernel[v0 + 1, u0 + 1] += fu * fv
    return (kernel / kernel.sum()).astype(np.float32)


def _smear_hand(
    frame: np.ndarray,
    rgb_s: np.ndarray,
    background_s: np.ndarray,
    window: tuple[slice, slice],
    s: int,
    kernel: np.ndarray,
) -> None:
    """Composite the hand's samples over ``frame`` (in place) smeared by ``kernel``: a moving
    object over a static background, ``blur(hand · α) + background · (1 − blur(α))``, so
    the background stays sharp and the hand's edges turn translucent along the motion."""
    height, width = frame.shape[:2]
    alpha_s = 1.0 - background_s.astype(np.float32)
    premult_s = rgb_s.astype(np.float32) * alpha_s[..., None]
    rows, cols = window
    size = (cols.stop - cols.start, rows.stop - rows.start)
    if s > 1:
        premult = cv2.resize(premult_s, size, interpolation=cv2.INTER_AREA)
        alpha = cv2.resize(alpha_s, size, interpolation=cv2.INTER_AREA)
    else:
        premult, alpha = premult_s, alpha_s
    m = kernel.shape[0] // 2
    r0, r1 = max(rows.start - m, 0), min(rows.stop + m, height)
    c0, c1 = max(cols.start - m, 0), min(cols.stop + m, width)
    hand = np.zeros((r1 - r0, c1 - c0, 3), dtype=np.float32)
    cover = np.zeros((r1 - r0, c1 - c0), dtype=np.float32)
    inner = (slice(rows.start - r0, rows.stop - r0), slice(cols.start - c0, cols.stop - c0))
    hand[inner] = premult
    cover[inner] = alpha
    hand = cv2.filter2D(hand, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    cover = cv2.filter2D(cover, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    under = frame[r0:r1, c0:c1].astype(np.float32)
    out = hand + under * (1.0 - np.clip(cover, 0.0, 1.0))[..., None]
    frame[r0:r1, c0:c1] = np.clip(out + 0.5, 0, 255).astype(np.uint8)


def subsample_chroma(frame_bgr: np.ndarray, mode: str) -> np.ndarray:
    """The frame with its chroma at an encoder's resolution: YCrCb (BT.601, OpenCV's), Cr
    and Cb area-averaged over 2×1 (``"4:2:2"``) or 2×2 (``"4:2:0"``) blocks and scaled
    back bilinearly as a decoder does; luma untouched (up to the round trip's rounding)."""
    if mode == "4:4:4":
        return frame_bgr
    if mode not in CHROMA_SUBSAMPLING:
        raise InputError(
            f"chroma subsampling must be one of {', '.join(CHROMA_SUBSAMPLING)}, got {mode!r}"
        )
    height, width = frame_bgr.shape[:2]
    ycc = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2YCrCb)
    small = ((width + 1) // 2, (height + 1) // 2 if mode == "4:2:0" else height)
    chroma = cv2.resize(ycc[..., 1:], small, interpolation=cv2.INTER_AREA)
    ycc[..., 1:] = cv2.resize(chroma, (width, height), interpolation=cv2.INTER_LINEAR)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR)


def jpeg_round_trip(frame_bgr: np.ndarray, quality: int) -> np.ndarray:
    """The frame JPEG-encoded at ``quality`` (1–100, full-resolution chroma) and decoded."""
    ok, data = cv2.imencode(
        ".jpg",
        frame_bgr,
        [
            cv2.IMWRITE_JPEG_QUALITY,
            int(quality),
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
        ],
    )
    decoded = cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else None
    if decoded is None:
        raise InputError(f"JPEG round trip failed at quality {quality}")
    return decoded


@lru_cache(maxsize=1)
def _normal_quantiles(levels: int = 65536) -> np.ndarray:
    """Standard normal quantiles at ``(k + 1/2) / levels``, float32: a lookup table that
    turns uniform 16-bit draws into Gaussian ones (inverse-CDF sampling; tails at 4.3σ).
    Cheaper than ``Generator.standard_normal`` for a frame's worth of noise."""
    normal = NormalDist()
    q = np.array([normal.inv_cdf((k + 0.5) / levels) for k in range(levels)])
    table = (q / q.std()).astype(np.float32)
    table.setflags(write=False)
    return table


class GloveRenderer:
    """Renders the glove seen by one camera, with ground truth.

    A thin stateful shell: it caches the camera's per-sample rays, the palm's texture and
    the background, and draws its sensor noise from ``rng``.

    Parameters
    ----------
    camera : the camera to render for (its distortion is honoured)
    glove : the glove and hand to render
    options : lighting, sampling and degradations
    rng : source of the background clutter (drawn once, here) and of the sensor noise
    """

    def __init__(
        self,
        camera: CameraModel,
        glove: GloveProfile,
        *,
        options: SceneOptions = SceneOptions(),
        rng: np.random.Generator,
    ) -> None:
        self.camera, self.glove, self.options = camera, glove, options
        self._rng = rng
        s = options.supersample
        self._camera_s = camera.scaled(s) if s > 1 else camera
        self._light = np.asarray(options.light_camera, dtype=np.float64)
        self._light = self._light / np.linalg.norm(self._light)
        self._grid = _RayGrid(camera)
        self._rays = _Rays.of(
            self._grid.tile(s, (0, camera.height * s), (0, camera.width * s)),
            self._light.astype(np.float32),
        )
        self._palm = _PalmGeometry.of(glove)
        self._texture = _face_texture(glove, self._palm)
        background = _background(
            rng,
            camera.width * s,
            camera.height * s,
            glove.cap_colors_rgb,
            clutter=options.clutter,
            cap_colored=options.cap_colored_clutter,
        )
        self._background_s = cv2.convertScaleAbs(background, alpha=options.brightness)
        self._background = (
            cv2.resize(
                self._background_s, (camera.width, camera.height), interpolation=cv2.INTER_AREA
            )
            if s > 1
            else self._background_s
        )
        self._shaded_colors = _shaded_color_table(glove, options.brightness)
        self._noise_table = _normal_quantiles() * np.float32(options.noise_sigma)
        self._cast_lut = (
            None
            if options.color_temperature_k == options.white_balance_k
            else _cast_lut(
                white_balance_gains(options.color_temperature_k, options.white_balance_k)
            )
        )

    def render(
        self,
        T_camera_palm: np.ndarray,
        angles_rad: np.ndarray,
        *,
        motion_px: np.ndarray | tuple[float, float] | None = None,
    ) -> RenderedFrame:
        """Render one frame.

        Parameters
        ----------
        T_camera_palm : (4, 4) float, mm; the palm (marker) frame in the camera frame
        angles_rad : (5, 4) float, radians; anatomical, ``DIGITS`` × chain order (not
            clamped: any angles render)
        motion_px : (2,) float, pixels (du, dv), or None
            The hand's image motion over this frame: the direction of the motion blur
            (``SceneOptions.motion_blur_px`` sets its length; below 0.01 px the hand is
            still and not blurred). Required when ``motion_blur_px > 0``, unused otherwise.

        Returns
        -------
        RenderedFrame

        Raises
        ------
        InputError
            A wrongly shaped or non-finite input, a transform that is not rigid, or motion
            blur without ``motion_px``.
        """
        T = _checked_transform(T_camera_palm)
        angles = _checked_angles(angles_rad)
        motion = None
        if self.options.motion_blur_px > 0:
            if motion_px is None:
                raise InputError(
                    "SceneOptions.motion_blur_px > 0 needs the hand's image "
                    "motion: pass motion_px=(du, dv) to render()"
                )
            motion = np.asarray(motion_px, dtype=np.float64)
            if motion.shape != (2,) or not np.all(np.isfinite(motion)):
                raise InputError(
                    f"motion_px must be two finite numbers (du, dv) in pixels, got {motion_px!r}"
                )
        joints_palm = self.glove.hand.joint_points_palm(angles)
        prims = _hand_primitives(
            self.glove, self._palm, T, joints_palm, forearm=self.options.forearm
        )
        raster = self._rasterize(T, prims)
        joints_camera = apply_transform(T, joints_palm)
        tips_camera = np.ascontiguousarray(joints_camera[:, 3])  # cv2 needs contiguous
        cap_fraction, cap_px = self._cap_visibility(raster, prims)
        truth = FrameTruth(
            T_camera_palm=T,
            angles_rad=angles,
            joints_camera=joints_camera,
            tips_camera=tips_camera,
            tips_px=self.camera.project(tips_camera),
            cap_visible_fraction=cap_fraction,
            cap_visible_px=cap_px,
            marker_visible_fraction=self._marker_visibility(raster, T),
        )
        return RenderedFrame(image_bgr=self._compose(raster, motion), truth=truth)

    # ------------------------------------------------------------------ rasterisation

    def _rasterize(self, T: np.ndarray, prims: _Primitives) -> _Raster:
        """Depth test every surface over the samples its projected box covers."""
        cam, palm = self._camera_s, self._palm
        side = _face_side(T, palm.rim)
        h = palm.marker_half
        a, b = prims.cylinders[:, 0], prims.cylinders[:, 1]
        r_cyl, r_sph = prims.cylinder_radii[:, None], prims.sphere_radii[:, None]
        groups = np.concatenate(
            [
                apply_transform(
                    T, _rect_outline(*palm.face_bounds(), 0.0 if side >= 0 else -2.0 * palm.rim)
                )[None],
                apply_transform(T, _rect_outline(-h, h, -h, h, 0.0))[None],
                _box_corners(np.minimum(a, b) - r_cyl, np.maximum(a, b) + r_cyl),
                _box_corners(prims.spheres - r_sph, prims.spheres + r_sph),
            ]
        )
        boxes = _boxes(cam, groups)
        clipped = _clip_boxes(boxes, cam.height, cam.width)
        cut = np.any(boxes != clipped, axis=1)  # the image border cuts the primitive
        drawn = (clipped[:, 1] > clipped[:, 0]) & (clipped[:, 3] > clipped[:, 2])
        drawn[0] &= side != 0
        drawn[1] = False  # the marker's box only tells whether the border cuts it
        n_cyl, n_caps = len(a), len(self.glove.hand.digits)
        cyl_boxes, sph_boxes = clipped[2 : 2 + n_cyl], clipped[2 + n_cyl :]
        own = np.zeros(n_caps, dtype=np.int64)
        if not drawn.any():
            return _Raster(None, None, sph_boxes[-n_caps:], own, cut[-n_caps:], bool(cut[1]))
        zbuffer = self._tile_buffer(clipped[drawn])
        face = self._draw_face(zbuffer, T, clipped[0], side) if drawn[0] else None
        ambient = self.options.ambient
        for i in np.flatnonzero(drawn[2 : 2 + n_cyl]):
            box = cyl_boxes[i]
            rays = self._rays.window(slice(box[0], box[1]), slice(box[2], box[3]))
            (a_i, b_i), r_i = prims.cylinders[i], float(prims.cylinder_radii[i])
            depth, cos_light = _cylinder_depth(rays, a_i, b_i, r_i, self._light)
            cap = prims.cylinder_caps[i]
            if cap >= 0:
                _hide_under_cap(
                    rays, depth, b_i, float(prims.sphere_radii[cap - n_caps]), self._light
                )
            zbuffer.draw(box, depth, _shade(cos_light, ambient), int(prims.cylinder_ids[i]))
        first_cap = len(prims.spheres) - n_caps
        for i in np.flatnonzero(drawn[2 + n_cyl :]):
            box = sph_boxes[i]
            rays = self._rays.window(slice(box[0], box[1]), slice(box[2], box[3]))
            c, r_i = prims.spheres[i], float(prims.sphere_radii[i])
            depth, cos_light = _sphere_depth(rays, c, r_i, self._light)
            if i >= first_cap:
                own[i - first_cap] = np.count_nonzero(depth < np.inf)
            zbuffer.draw(box, depth, _shade(cos_light, ambient), int(prims.sphere_ids[i]))
        return _Raster(zbuffer, face, sph_boxes[-n_caps:], own, cut[-n_caps:], bool(cut[1]))

    def _tile_buffer(self, boxes: np.ndarray) -> _ZBuffer:
        """A z-buffer over the union of ``boxes``, widened to whole output pixels."""
        s = self.options.supersample
        r0, c0 = boxes[:, 0].min() // s * s, boxes[:, 2].min() // s * s
        r1, c1 = -(-boxes[:, 1].max() // s) * s, -(-boxes[:, 3].max() // s) * s
        return _ZBuffer((int(r0), int(r1)), (int(c0), int(c1)))

    def _draw_face(
        self, zbuffer: _ZBuffer, T: np.ndarray, box: np.ndarray, side: int
    ) -> _FaceSamples | None:
        """Depth test the palm's front-facing flat face; sample the printed one finely."""
        palm = self._palm
        T_plane = T if side > 0 else T @ _translation(0.0, 0.0, -2.0 * palm.rim)
        rays = self._rays.window(slice(box[0], box[1]), slice(box[2], box[3]))
        depth, X, Y = _plane_window(rays.x, rays.y, _plane_homography(T_plane))
        inside = palm.in_face(X, Y) if side > 0 else palm.in_flat(X, Y)
        depth[~inside] = np.inf
        shade = float(_shade(side * float(T[:3, 2] @ self._light), self.options.ambient))
        zbuffer.draw(box, depth, shade, _PALM_TOP if side > 0 else _CLOTH)
        return self._sample_print(T, box, shade) if side > 0 else None

    def _sample_print(self, T: np.ndarray, box: np.ndarray, shade: float) -> _FaceSamples:
        """The printed face over ``box`` (sampling-level pixels), ``marker_supersample``
        samples per output pixel per axis, block-averaged to the sampling level."""
        s, k = self.options.supersample, self.options.marker_supersample
        m = k // s
        xy = self._grid.tile(
            k, (int(box[0]) * m, int(box[1]) * m), (int(box[2]) * m, int(box[3]) * m)
        )
        tex = self._texture
        H_face_norm = _plane_homography(T)
        spacing = _footprint_mm(H_face_norm, T[:3, 3], self.camera, k)
        level = tex.level_for(spacing)
        _, col, row = _plane_window(xy[..., 0], xy[..., 1], tex.A_tex_face(level) @ H_face_norm)
        color = cv2.remap(
            tex.levels[level],
            col,
            row,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=CLOTH_RGB[::-1],
        )
        (c0, c1), (r0, r1) = (
            np.array(tex.marker_cols) / 2**level - 0.5,
            np.array(tex.marker_rows) / 2**level - 0.5,
        )
        marker = ((col >= c0) & (col < c1) & (row >= r0) & (row < r1)).astype(np.float32)
        if m > 1:
            size = (int(box[3] - box[2]), int(box[1] - box[0]))
            color = cv2.resize(color, size, interpolation=cv2.INTER_AREA)
            marker = cv2.resize(marker, size, interpolation=cv2.INTER_AREA)
        return _FaceSamples(box=box, color_bgr=color, marker_cover=marker, shade=shade)

    # ------------------------------------------------------------------ output

    def _compose(self, raster: _Raster, motion_px: np.ndarray | None) -> np.ndarray:
        """The shaded samples over the background, block-averaged, then the camera's
        degradations in order: colour cast, motion blur of the hand, blur, noise, chroma
        subsampling, JPEG."""
        opts = self.options
        frame = self._background.copy()
        zb = raster.zbuffer
        if zb is not None:
            s = opts.supersample
            h, w = zb.ids.shape
            level = cv2.convertScaleAbs(zb.shade, alpha=255.0).astype(np.uint16)
            rgb = np.take(self._shaded_colors, zb.ids.astype(np.uint16) * 256 + level, axis=0)
            face = raster.face
            if face is not None:
                window = zb.local(face.box)
                printed = cv2.convertScaleAbs(face.color_bgr, alpha=face.shade * opts.brightness)
                top = (zb.ids[window] == _PALM_TOP).view(np.uint8)
                rgb[window] = cv2.copyTo(printed, top, rgb[window])
            background = (zb.ids == _BACKGROUND).view(np.uint8)
            rows = slice(zb.r0 // s, (zb.r0 + h) // s)
            cols = slice(zb.c0 // s, (zb.c0 + w) // s)
            if motion_px is not None and float(np.hypot(*motion_px)) >= 0.01:
                _smear_hand(
                    frame,
                    rgb,
                    background,
                    (rows, cols),
                    s,
                    _line_kernel(opts.motion_blur_px, motion_px),
                )
            else:
                rgb = cv2.copyTo(
                    self._background_s[zb.r0 : zb.r0 + h, zb.c0 : zb.c0 + w], background, rgb
                )
                if s > 1:
                    rgb = cv2.resize(rgb, (w // s, h // s), interpolation=cv2.INTER_AREA)
                frame[rows, cols] = rgb
        if self._cast_lut is not None:
            frame = cv2.LUT(frame, self._cast_lut)
        if opts.blur_px > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), opts.blur_px)
        if opts.noise_sigma > 0:
            draws = self._rng.integers(0, len(self._noise_table), frame.shape, dtype=np.uint16)
            frame = cv2.add(frame, np.take(self._noise_table, draws), dtype=cv2.CV_8U)
        if opts.chroma_subsample != "4:4:4":
            frame = subsample_chroma(frame, opts.chroma_subsample)
        if opts.jpeg_quality is not None:
            frame = jpeg_round_trip(frame, opts.jpeg_quality)
        return frame

    def _cap_visibility(self, raster: _Raster, prims: _Primitives) -> tuple[np.ndarray, np.ndarray]:
        """Visible fraction (of the unoccluded silhouette) and visible pixels of each cap."""
        s2 = self.options.supersample**2
        caps = prims.spheres[-len(raster.cap_boxes) :]
        radii = prims.sphere_radii[-len(raster.cap_boxes) :]
        visible = np.zeros(len(caps))
        if raster.zbuffer is not None:
            for i, box in enumerate(raster.cap_boxes):
                ids = raster.zbuffer.ids[raster.zbuffer.local(box)]
                visible[i] = np.count_nonzero(ids == _CAP0 + i) / s2
        # Where the image border cuts a cap, its unoccluded area extends beyond the image.
        unbounded = np.array(
            [
                _sphere_area_px(self.camera, c, float(r)) if cut else 0.0
                for c, r, cut in zip(caps, radii, raster.cap_cut, strict=True)
            ]
        )
        whole = np.maximum(raster.cap_own_samples / s2, unbounded)
        fraction = np.divide(visible, whole, out=np.zeros(len(caps)), where=whole > 0)
        return np.clip(fraction, 0.0, 1.0), np.rint(visible).astype(np.int64)

    def _marker_visibility(self, raster: _Raster, T: np.ndarray) -> float:
        """Visible fraction of the marker's square (the border included)."""
        face = raster.face
        if face is None or raster.zbuffer is None:
            return 0.0
        top = raster.zbuffer.ids[raster.zbuffer.local(face.box)] == _PALM_TOP
        visible = float(face.marker_cover[top].sum())
        whole = float(face.marker_cover.sum())
        if raster.marker_cut:
            whole = max(
                whole,
                _square_area_px(self.camera, T, self._palm.marker_half)
                * self.options.supersample**2,
            )
        return min(1.0, visible / whole) if whole > 0 else 0.0


@dataclass(frozen=True)
class _FaceSamples:
    """The printed face at the sampling level over ``box`` (sampling-level pixels):
    unshaded uint8 colour, marker coverage in [0, 1], and its shade."""

    box: np.ndarray
    color_bgr: np.ndarray
    marker_cover: np.ndarray
    shade: float


@dataclass(frozen=True)
class _Raster:
    """One frame's samples: the z-buffer over the hand's tile (None if nothing is in
    view), the printed face (None unless front-facing and in view), each cap's box and
    unoccluded sample count, and whether the image border cuts the caps and the marker."""

    zbuffer: _ZBuffer | None
    face: _FaceSamples | None
    cap_boxes: np.ndarray
    cap_own_samples: np.ndarray
    cap_cut: np.ndarray
    marker_cut: bool


def _translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _face_side(T_camera_palm: np.ndarray, rim: float) -> int:
    """+1 if the camera sees the palm's top face, -1 its bottom face, 0 neither (edge-on)."""
    R, o = T_camera_palm[:3, :3], T_camera_palm[:3, 3]
    camera_z_palm = -float(R[:, 2] @ o)
    return 1 if camera_z_palm > 0 else (-1 if camera_z_palm < -2.0 * rim else 0)
