"""The hand skeleton: digits, joint limits, couplings and forward kinematics.

Every digit is the thesis's four-joint chain (table 4.1, modified Denavit–Hartenberg): an
abduction joint about the base's z axis, then three flexion joints about parallel axes.
Angles are anatomical (see docs/conventions.md): flexion positive toward the palm,
abduction positive toward the thumb; ``abduction_sign`` turns abduction into the chain's
DH angle θ0 for the hand's side.

Arrays of angles have shape ``(..., 4)`` per digit in chain order
``[abduction, flexion1, flexion2, flexion3]`` (fingers: MCP abd, MCP, PIP, DIP; thumb:
CM radial, CM palmar, MP, IP), radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from imageglove.geometry import apply_transform, is_rigid_transform

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
FINGERS: tuple[str, ...] = DIGITS[1:]

#: Names of the four chain joints, per digit, in chain order.
JOINT_NAMES: dict[str, tuple[str, str, str, str]] = {
    "thumb": ("cm_radial", "cm_palmar", "mp", "ip"),
    **{f: ("mcp_abduction", "mcp", "pip", "dip") for f in FINGERS},
}

Handedness = Literal["right", "left"]

#: Thesis table 3.2, degrees, chain order.
THESIS_LIMITS_DEG: dict[str, tuple[tuple[float, float], ...]] = {
    "thumb": ((0.0, 60.0), (0.0, 90.0), (0.0, 60.0), (0.0, 80.0)),
    **{f: ((-20.0, 20.0), (0.0, 90.0), (0.0, 100.0), (0.0, 80.0)) for f in FINGERS},
}


def handedness_sign(handedness: Handedness) -> float:
    """DH θ0 per unit of anatomical abduction: ``+y_base`` is ulnar on a right hand."""
    return -1.0 if handedness == "right" else 1.0


@dataclass(frozen=True)
class Coupling:
    """Within-digit joint couplings of thesis eqs. 4.4–4.5, angles in radians.

    ``flexion1 = alpha·θ2³ + beta·θ2² + gamma·θ2`` (the MCP–PIP S-curve) and
    ``flexion3 = delta·θ2`` (DIP from PIP), with θ2 the second flexion joint (PIP / MP).
    """

    alpha: float
    beta: float
    gamma: float
    delta: float

    def flexion1(self, theta2: np.ndarray) -> np.ndarray:
        t = np.asarray(theta2, dtype=np.float64)
        return ((self.alpha * t + self.beta) * t + self.gamma) * t

    def flexion1_slope(self, theta2: np.ndarray) -> np.ndarray:
        """d flexion1 / d θ2 (the S-curve's slope, used by the thesis for CCD damping)."""
        t = np.asarray(theta2, dtype=np.float64)
        return (3.0 * self.alpha * t + 2.0 * self.beta) * t + self.gamma

    def flexion3(self, theta2: np.ndarray) -> np.ndarray:
        return self.delta * np.asarray(theta2, dtype=np.float64)


def s_curve_coupling(
    flexion1_max_rad: float,
    theta2_max_rad: float,
    *,
    start_slope: float = 0.5,
    delta: float = 2.0 / 3.0,
) -> Coupling:
    """A coupling whose S-curve runs from (0, 0) to (θ2_max, flexion1_max).

    In normalised units u = θ2/θ2_max the curve is ``f(u) = a u³ + b u² + c u`` with its
    inflection at u = 1/2 and ``f(1) = 1``; ``c = start_slope`` fixes the shape
    (c < 1: slow–fast–slow). See docs/glove-profile.md for where the defaults come from.
    """
    c = float(start_slope)
    a = 2.0 * (c - 1.0)
    b = -1.5 * a
    s, m = float(flexion1_max_rad), float(theta2_max_rad)
    return Coupling(alpha=s * a / m**3, beta=s * b / m**2, gamma=s * c / m, delta=float(delta))


@dataclass(frozen=True)
class DigitModel:
    """One digit's kinematics in the palm (marker) frame.

    Parameters
    ----------
    name : one of ``DIGITS``
    T_palm_base : (4, 4) float64, mm; the base frame (docs/conventions.md) in the palm frame
    lengths_mm : (3,) float64, mm; L1, L2, L3 (to the cap centre)
    limits_rad : (4, 2) float64, radians; [min, max] per chain joint, anatomical signs
    coupling : the thesis couplings of this digit
    abduction_sign : +1 or -1; DH θ0 = abduction_sign · abduction
    radius_mm : skin radius of the digit (display and rendering)
    cap_radius_mm : radius of the fingertip cap, centred on the tip
    """

    name: str
    T_palm_base: np.ndarray
    lengths_mm: np.ndarray
    limits_rad: np.ndarray
    coupling: Coupling
    abduction_sign: float
    radius_mm: float = 8.0
    cap_radius_mm: float = 9.0

    def __post_init__(self) -> None:
        T = np.array(self.T_palm_base, dtype=np.float64)
        L = np.array(self.lengths_mm, dtype=np.float64).reshape(-1)
        lim = np.array(self.limits_rad, dtype=np.float64)
        if self.name not in DIGITS:
            raise ValueError(f"unknown digit {self.name!r}; expected one of {DIGITS}")
        if not is_rigid_transform(T):
            raise ValueError(
                f"{self.name}: T_palm_base must be a finite 4x4 rigid transform (orthonormal "
                "rotation, determinant +1, last row 0 0 0 1)"
            )
        if L.shape != (3,) or np.any(L <= 0):
            raise ValueError(f"{self.name}: lengths_mm must be three positive lengths")
        if lim.shape != (4, 2) or np.any(lim[:, 0] > lim[:, 1]):
            raise ValueError(f"{self.name}: limits_rad must be (4, 2) with min <= max")
        if self.abduction_sign not in (-1.0, 1.0):
            raise ValueError(f"{self.name}: abduction_sign must be +1 or -1")
        for a in (T, L, lim):
            a.setflags(write=False)
        object.__setattr__(self, "T_palm_base", T)
        object.__setattr__(self, "lengths_mm", L)
        object.__setattr__(self, "limits_rad", lim)

    def clamp(self, angles_rad: np.ndarray) -> np.ndarray:
        """Angles clipped to this digit's joint limits, shape preserved."""
        return np.clip(angles_rad, self.limits_rad[:, 0], self.limits_rad[:, 1])

    def coupled_angles(
        self, theta2: np.ndarray, abduction_rad: float | np.ndarray = 0.0
    ) -> np.ndarray:
        """Angles ``(N, 4)`` on the coupling curve for second-flexion values ``theta2 (N,)``,
        with the given abduction (the thesis fixes it at the centre of its range)."""
        t = np.atleast_1d(np.asarray(theta2, dtype=np.float64))
        out = np.empty((t.size, 4))
        out[:, 0] = abduction_rad
        out[:, 1] = self.coupling.flexion1(t)
        out[:, 2] = t
        out[:, 3] = self.coupling.flexion3(t)
        return out

    def joint_points_base(self, angles_rad: np.ndarray) -> np.ndarray:
        """Joint centres and tip in the base frame, eq. 4.3 generalised to every joint.

        Parameters
        ----------
        angles_rad : (..., 4) radians, anatomical, chain order

        Returns
        -------
        (..., 4, 3) float64, mm, base frame: [joint 1 (MCP/CM), joint 2, joint 3, tip]
        """
        a = np.asarray(angles_rad, dtype=np.float64)
        th0 = self.abduction_sign * a[..., 0]
        cum = np.cumsum(a[..., 1:], axis=-1)  # θ1, θ1+θ2, θ1+θ2+θ3
        L = self.lengths_mm
        reach = np.cumsum(L * np.cos(cum), axis=-1)  # in-plane distance along x1
        height = np.cumsum(L * np.sin(cum), axis=-1)  # toward the palm (+z)
        zeros = np.zeros(a.shape[:-1] + (1,))
        reach = np.concatenate([zeros, reach], axis=-1)
        height = np.concatenate([zeros, height], axis=-1)
        c0, s0 = np.cos(th0)[..., None], np.sin(th0)[..., None]
        return np.stack([c0 * reach, s0 * reach, height], axis=-1)

    def joint_points_palm(self, angles_rad: np.ndarray) -> np.ndarray:
        """:meth:`joint_points_base` in the palm frame, (..., 4, 3) mm."""
        p = self.joint_points_base(angles_rad)
        return apply_transform(self.T_palm_base, p)

    def tip_palm(self, angles_rad: np.ndarray) -> np.ndarray:
        """Tip (cap centre) in the palm frame, (..., 3) mm."""
        return self.joint_points_palm(angles_rad)[..., 3, :]

    def trajectory_palm(
        self, samples: int = 64, *, abduction_rad: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """The fingertip trajectory r(θ2) of eq. 4.6 sampled over θ2's range.

        Returns
        -------
        theta2 : (samples,) radians, increasing
        tips_palm : (samples, 3) mm, palm frame
        """
        lo, hi = self.limits_rad[2]
        theta2 = np.linspace(lo, hi, samples)
        angles = self.clamp(self.coupled_angles(theta2, abduction_rad))
        return theta2, self.tip_palm(angles)


@dataclass(frozen=True)
class HandModel:
    """Five digits of one hand, in ``DIGITS`` order."""

    handedness: Handedness
    digits: tuple[DigitModel, ...]
    # the digits' parameters stacked, so that all five go through FK at once
    _lengths_mm: np.ndarray = field(init=False, repr=False, compare=False)
    _signs: np.ndarray = field(init=False, repr=False, compare=False)
    _R_palm_base: np.ndarray = field(init=False, repr=False, compare=False)
    _t_palm_base: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.handedness not in ("right", "left"):
            raise ValueError(f"handedness must be 'right' or 'left', got {self.handedness!r}")
        names = tuple(d.name for d in self.digits)
        if names != DIGITS:
            raise ValueError(f"digits must be {DIGITS} in that order, got {names}")
        stacked = {
            "_lengths_mm": np.stack([d.lengths_mm for d in self.digits]),
            "_signs": np.array([d.abduction_sign for d in self.digits], dtype=np.float64),
            "_R_palm_base": np.stack([d.T_palm_base[:3, :3] for d in self.digits]),
            "_t_palm_base": np.stack([d.T_palm_base[:3, 3] for d in self.digits]),
        }
        for name, value in stacked.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def digit(self, name: str) -> DigitModel:
        return self.digits[DIGITS.index(name)]

    def joint_points_palm(self, angles_rad: np.ndarray) -> np.ndarray:
        """(5, 4, 3) mm, palm frame: every digit's joints and tip for angles (5, 4) rad
        (``DigitModel.joint_points_palm`` of each, computed together)."""
        a = np.asarray(angles_rad, dtype=np.float64)
        th0 = self._signs * a[:, 0]
        cum = np.cumsum(a[:, 1:], axis=-1)
        L = self._lengths_mm
        reach = np.zeros((5, 4))
        height = np.zeros((5, 4))
        reach[:, 1:] = np.cumsum(L * np.cos(cum), axis=-1)
        height[:, 1:] = np.cumsum(L * np.sin(cum), axis=-1)
        p = np.stack(
            [np.cos(th0)[:, None] * reach, np.sin(th0)[:, None] * reach, height], axis=-1
        )  # (5, 4, 3) base frames
        return np.einsum("dij,dkj->dki", self._R_palm_base, p) + self._t_palm_base[:, None, :]

    def tips_palm(self, angles_rad: np.ndarray) -> np.ndarray:
        """(5, 3) mm, palm frame."""
        return self.joint_points_palm(angles_rad)[:, 3, :]

    def clamp(self, angles_rad: np.ndarray) -> np.ndarray:
        a = np.asarray(angles_rad, dtype=np.float64)
        return np.stack([d.clamp(a[i]) for i, d in enumerate(self.digits)])

    def limits_rad(self) -> np.ndarray:
        """(5, 4, 2) radians."""
        return np.stack([d.limits_rad for d in self.digits])
