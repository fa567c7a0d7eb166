"""Platform kinematics: a deck on a central universal joint, tilted by prismatic actuators.

Frames (DESIGN §2): the base frame is fixed to the floor with its origin at the pivot,
x forward (the way the chair faces), y left, z up; the platform frame moves with the deck
and coincides with the base frame when level. The pivot is a universal joint whose outer
axis is the base's y axis (pitch) and whose inner axis is the deck's x axis (roll), so
the deck's rotation is ``R = R_y(−θ) · R_x(φ_c)`` (nose up is a negative rotation about
+y; left side up is a positive rotation about +x).

The attitude the rest of the engine speaks is the chair's (:func:`engine.chair.attitude`):
pitch θ with ``sin θ`` the height gained per metre along the deck's forward axis, roll φ
with ``sin φ`` the height gained per metre along its lateral axis. With the joint above,
the forward axis is ``(cos θ, 0, sin θ)`` exactly and the lateral axis rises by
``cos θ · sin φ_c``, so ``sin φ = cos θ · sin φ_c``: the joint's own roll angle φ_c and
the attitude's φ differ only when pitched (by 0.4 % of the roll at 5° of pitch).

Actuator i joins a point ``a_i`` of the deck (platform frame) to a point ``b_i`` of the
base; its length is ``|R a_i − b_i|`` and its *extension* (what the rig reports, 0 at the
retracted end) is that length minus its retracted length, fixed by the extension the
geometry puts it at when the deck is level. Inverse kinematics is that formula, exact.
Forward kinematics (extensions → attitude) has no closed form in general and is solved by
Newton's method on (θ, φ_c) — Gauss-Newton with three actuators, whose extensions
over-determine the two angles (the tick's warm solver: :mod:`engine.platform.forward_solver`).
Tests: docs/platform.md and tests/engine/platform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

_FK_TOL_RAD = 1e-13
"""Newton stops when its correction is below this [rad]."""
_FK_MAX_ITER = 30


class KinematicsError(ValueError):
    """An attitude or extension set the platform cannot take (or a bad geometry)."""


@dataclass(frozen=True)
class PlatformGeometry:
    """Where the actuators attach, and their extension when the deck is level.

    ``platform_points_m``: each actuator's deck attachment ``a_i`` [m] in the platform
    frame, from the pivot. ``base_points_m``: its floor attachment ``b_i`` [m] in the base
    frame, from the pivot. ``level_extension_m``: every actuator's extension [m] when the
    deck is level (its retracted length follows). Two or three actuators; at least two of
    them must lie off a common line through the pivot, or they cannot give pitch *and*
    roll.
    """

    platform_points_m: tuple[Vec3, ...]
    base_points_m: tuple[Vec3, ...]
    level_extension_m: float = 0.076

    def __post_init__(self) -> None:
        n = len(self.platform_points_m)
        if not 2 <= n <= 3:
            raise KinematicsError(f"platform: 2 or 3 actuators are supported, got {n}")
        if len(self.base_points_m) != n:
            raise KinematicsError(
                f"platform: {n} deck points but {len(self.base_points_m)} base points"
            )
        for label, points in (("deck", self.platform_points_m), ("base", self.base_points_m)):
            for i, p in enumerate(points):
                if len(p) != 3 or not all(
                    isinstance(c, (int, float)) and math.isfinite(c) for c in p
                ):
                    raise KinematicsError(f"platform: {label} point {i} must be 3 finite numbers")
        if not (math.isfinite(self.level_extension_m) and self.level_extension_m >= 0.0):
            raise KinematicsError("platform: level_extension_m must be a non-negative number")
        for i, (a, b) in enumerate(zip(self.platform_points_m, self.base_points_m, strict=True)):
            if math.dist(a, b) <= self.level_extension_m:
                raise KinematicsError(
                    f"platform: actuator {i} is shorter at level ({math.dist(a, b):g} m) "
                    f"than its level extension ({self.level_extension_m:g} m)"
                )
        # Rank: the level Jacobian must map (pitch, roll) onto the extensions one to one.
        jac = PlatformKinematics(self).jacobian(0.0, 0.0)
        if _rank2_det(jac) < 1e-6:
            raise KinematicsError(
                "platform: the actuators cannot give both pitch and roll (they lie on one "
                "line through the pivot)"
            )

    @property
    def n_actuators(self) -> int:
        return len(self.platform_points_m)

    @classmethod
    def rear_pair(
        cls,
        behind_m: float = 0.20,
        half_spacing_m: float = 0.20,
        length_at_level_m: float = 0.40,
        level_extension_m: float = 0.076,
    ) -> PlatformGeometry:
        """Two vertical actuators at the deck's rear corners, the pivot ahead of them.

        Actuator 0 is rear-left at (−behind, +half_spacing, 0), actuator 1 rear-right at
        (−behind, −half_spacing, 0); both stand vertical at level, ``length_at_level_m``
        pin to pin. Together they pitch the deck (both down: nose up); against each other
        they roll it (left up, right down: roll positive).
        """
        pts: tuple[Vec3, ...] = (
            (-behind_m, half_spacing_m, 0.0),
            (-behind_m, -half_spacing_m, 0.0),
        )
        return cls.vertical(pts, length_at_level_m, level_extension_m)

    @classmethod
    def front_and_rear_pair(
        cls,
        reach_m: float = 0.20,
        half_spacing_m: float = 0.20,
        length_at_level_m: float = 0.40,
        level_extension_m: float = 0.076,
    ) -> PlatformGeometry:
        """Three vertical actuators: front centre (+reach, 0) and the two rear corners."""
        pts: tuple[Vec3, ...] = (
            (reach_m, 0.0, 0.0),
            (-reach_m, half_spacing_m, 0.0),
            (-reach_m, -half_spacing_m, 0.0),
        )
        return cls.vertical(pts, length_at_level_m, level_extension_m)

    @classmethod
    def vertical(
        cls, platform_points_m: tuple[Vec3, ...], length_at_level_m: float, level_extension_m: float
    ) -> PlatformGeometry:
        """Actuators standing vertical at level, each base point straight below its deck point."""
        base = tuple((x, y, z - length_at_level_m) for x, y, z in platform_points_m)
        return cls(tuple(platform_points_m), base, level_extension_m)


def _rank2_det(jac: tuple[tuple[float, float], ...]) -> float:
    """Largest |2×2 minor| of an n×2 matrix: > 0 when its columns are independent."""
    best = 0.0
    for i in range(len(jac)):
        for j in range(i + 1, len(jac)):
            best = max(best, abs(jac[i][0] * jac[j][1] - jac[i][1] * jac[j][0]))
    return best


class PlatformKinematics:
    """Exact inverse kinematics and Newton forward kinematics of one geometry.

    ``inverse`` and ``forward`` are real-time safe (floats and small tuples only);
    ``forward`` starts from a guess, which the loop keeps warm (the previous tick's
    attitude), so it converges in one or two iterations.
    """

    def __init__(self, geometry: PlatformGeometry) -> None:
        self.geometry = geometry
        self.n = geometry.n_actuators
        self._a = tuple((float(x), float(y), float(z)) for x, y, z in geometry.platform_points_m)
        self._b = tuple((float(x), float(y), float(z)) for x, y, z in geometry.base_points_m)
        self._retracted_m = tuple(
            math.dist(a, b) - geometry.level_extension_m
            for a, b in zip(self._a, self._b, strict=True)
        )
        # Per actuator, flat: (ax, ay, az, bx, by, bz, retracted length) for the hot paths.
        self._consts = tuple(
            (*a, *b, r) for a, b, r in zip(self._a, self._b, self._retracted_m, strict=True)
        )

    # -- attitude ↔ joint angles ----------------------------------------------------------

    @staticmethod
    def joint_roll(pitch_rad: float, roll_rad: float) -> float:
        """The joint's inner angle φ_c for an attitude: sin φ_c = sin φ / cos θ."""
        s = math.sin(roll_rad) / math.cos(pitch_rad)
        if not -1.0 < s < 1.0:
            raise KinematicsError(
                f"attitude pitch {pitch_rad!r} rad, roll {roll_rad!r} rad is not reachable"
            )
        return math.asin(s)

    @staticmethod
    def rotation(pitch_rad: float, joint_roll_rad: float) -> tuple[Vec3, Vec3, Vec3]:
        """R = R_y(−θ)·R_x(φ_c) as rows (platform → base)."""
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        cr, sr = math.cos(joint_roll_rad), math.sin(joint_roll_rad)
        return ((cp, -sp * sr, -sp * cr), (0.0, cr, -sr), (sp, cp * sr, cp * cr))

    # -- inverse ----------------------------------------------------------------------------

    def lengths_m(self, pitch_rad: float, roll_rad: float) -> tuple[float, ...]:
        """Pin-to-pin actuator lengths [m] at an attitude (pitch, roll) [rad]."""
        return self._lengths(pitch_rad, self.joint_roll(pitch_rad, roll_rad))

    def _lengths(self, pitch: float, jroll: float) -> tuple[float, ...]:
        cp, sp = math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(jroll), math.sin(jroll)
        out = []
        for ax, ay, az, bx, by, bz, _ in self._consts:
            px = cp * ax - sp * (sr * ay + cr * az) - bx
            py = cr * ay - sr * az - by
            pz = sp * ax + cp * (sr * ay + cr * az) - bz
            out.append(math.sqrt(px * px + py * py + pz * pz))
        return tuple(out)

    def inverse(self, pitch_rad: float, roll_rad: float) -> tuple[float, ...]:
        """Actuator extensions [m] that put the deck at (pitch, roll) [rad]: exact.

        Real-time safe (about 2 µs for two actuators); raises :class:`KinematicsError`
        for an attitude the joint cannot take (|sin φ| ≥ cos θ).
        """
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        s = math.sin(roll_rad) / cp
        if not -1.0 < s < 1.0:
            raise KinematicsError(
                f"attitude pitch {pitch_rad!r} rad, roll {roll_rad!r} rad is not reachable"
            )
        sr = s
        cr = math.sqrt(1.0 - s * s)
        out = []
        sqrt = math.sqrt
        for ax, ay, az, bx, by, bz, r in self._consts:
            u = sr * ay + cr * az
            px = cp * ax - sp * u - bx
            py = cr * ay - sr * az - by
            pz = sp * ax + cp * u - bz
            out.append(sqrt(px * px + py * py + pz * pz) - r)
        return tuple(out)

    def level_extensions_m(self) -> tuple[float, ...]:
        """Every actuator's extension [m] with the deck level."""
        return self.inverse(0.0, 0.0)

    def jacobian(self, pitch_rad: float, roll_rad: float) -> tuple[tuple[float, float], ...]:
        """∂extension_i/∂(pitch, roll) [m/rad], one row per actuator (roll as the attitude's φ)."""
        jroll = self.joint_roll(pitch_rad, roll_rad)
        rows = self._joint_jacobian(pitch_rad, jroll)[1]
        # Chain rule to the attitude's roll: sin φ = cos θ sin φ_c.
        cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
        cr, sr = math.cos(jroll), math.sin(jroll)
        dphic_dphi = math.cos(roll_rad) / (cp * cr)
        dphic_dtheta = sp * sr / (cp * cr)
        return tuple((dt + dr * dphic_dtheta, dr * dphic_dphi) for dt, dr in rows)

    def _joint_jacobian(
        self, pitch: float, jroll: float
    ) -> tuple[tuple[float, ...], tuple[tuple[float, float], ...]]:
        """(lengths, ∂length/∂(θ, φ_c) rows) at joint angles (θ, φ_c)."""
        cp, sp = math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(jroll), math.sin(jroll)
        lengths = []
        rows = []
        for (ax, ay, az), (bx, by, bz) in zip(self._a, self._b, strict=True):
            ux = -sp * sr * ay - sp * cr * az
            uz = cp * sr * ay + cp * cr * az
            px = cp * ax + ux - bx
            py = cr * ay - sr * az - by
            pz = sp * ax + uz - bz
            ell = math.sqrt(px * px + py * py + pz * pz)
            # ∂(R a)/∂θ = (−sθ ax − cθ(sφ ay + cφ az), 0, cθ ax − sθ(sφ ay + cφ az))
            dt = px * (-sp * ax - cp * (sr * ay + cr * az)) + pz * (
                cp * ax - sp * (sr * ay + cr * az)
            )
            # ∂(R a)/∂φ_c = (−sθ(cφ ay − sφ az), −sφ ay − cφ az, cθ(cφ ay − sφ az))
            w = cr * ay - sr * az
            dr = px * (-sp * w) + py * (-sr * ay - cr * az) + pz * (cp * w)
            lengths.append(ell)
            rows.append((dt / ell, dr / ell))
        return tuple(lengths), tuple(rows)

    # -- forward ----------------------------------------------------------------------------

    def forward(
        self,
        extensions_m: tuple[float, ...],
        guess: tuple[float, float] = (0.0, 0.0),
        tol_rad: float = _FK_TOL_RAD,
    ) -> tuple[float, float, int]:
        """(pitch, roll, iterations) of the deck whose actuators are at ``extensions_m``.

        Newton (Gauss-Newton for three actuators) on the joint angles from ``guess``
        (pitch, roll) [rad] until the correction is below ``tol_rad``. Raises
        :class:`KinematicsError` for extensions no attitude produces (not converging,
        or non-finite). Real-time safe.
        """
        if len(extensions_m) != self.n:
            raise KinematicsError(f"forward: {len(extensions_m)} extensions for {self.n} actuators")
        pitch = guess[0]
        s = math.sin(guess[1]) / math.cos(pitch) if -1.5 < pitch < 1.5 else 2.0
        jroll = math.asin(s) if -1.0 < s < 1.0 else 0.0
        if not (-1.0 < s < 1.0):
            pitch = 0.0
        for it in range(1, _FK_MAX_ITER + 1):
            step = self._newton_step(pitch, jroll, extensions_m)
            if step is None:
                break
            d_pitch, d_jroll = step
            pitch += d_pitch
            jroll += d_jroll
            if not (-1.5 < pitch < 1.5 and -1.5 < jroll < 1.5):
                break
            if -tol_rad < d_pitch < tol_rad and -tol_rad < d_jroll < tol_rad:
                return pitch, math.asin(math.cos(pitch) * math.sin(jroll)), it
        raise KinematicsError(f"forward: no attitude gives extensions {extensions_m!r}")

    def _newton_step(
        self, pitch: float, jroll: float, extensions_m: tuple[float, ...]
    ) -> tuple[float, float] | None:
        """One (Gauss-)Newton correction of the joint angles (θ, φ_c), or None if singular.

        Solves the normal equations JᵀJ Δ = −Jᵀf, f_i = length_i − wanted length_i
        (exactly Newton's step when J is square). Real-time safe.
        """
        cp, sp = math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(jroll), math.sin(jroll)
        sqrt = math.sqrt
        a11 = a12 = a22 = g1 = g2 = 0.0
        for i, (ax, ay, az, bx, by, bz, r) in enumerate(self._consts):
            u = sr * ay + cr * az
            w = cr * ay - sr * az
            qx = cp * ax - sp * u  # R a
            qz = sp * ax + cp * u
            px = qx - bx
            py = w - by
            pz = qz - bz
            ell = sqrt(px * px + py * py + pz * pz)
            f = ell - r - extensions_m[i]
            # ∂(R a)/∂θ = (−qz, 0, qx); ∂(R a)/∂φ_c = (−sθ w, −u, cθ w).
            jt = (pz * qx - px * qz) / ell
            jr = (w * (pz * cp - px * sp) - py * u) / ell
            a11 += jt * jt
            a12 += jt * jr
            a22 += jr * jr
            g1 += jt * f
            g2 += jr * f
        det = a11 * a22 - a12 * a12
        if not det > 1e-30:
            return None
        return (a12 * g2 - a22 * g1) / det, (a12 * g1 - a11 * g2) / det

    def max_tilt_rate_per_speed(self) -> float:
        """Largest tilt rate per unit actuator speed at level [rad/s per m/s].

        The ∞-norm of the pseudo-inverse of the level Jacobian: no combination of
        actuators each moving at most v tilts the deck faster than v times this, so
        ``1 / max_tilt_rate_per_speed()`` is the lever arm the safety layer's levelling
        speed is computed with.
        """
        jac = self.jacobian(0.0, 0.0)
        a11 = sum(r[0] * r[0] for r in jac)
        a12 = sum(r[0] * r[1] for r in jac)
        a22 = sum(r[1] * r[1] for r in jac)
        det = a11 * a22 - a12 * a12
        # pinv = (JᵀJ)⁻¹ Jᵀ: row k of it, summed in absolute value over actuators.
        rows = [
            [(a22 * r[0] - a12 * r[1]) / det for r in jac],
            [(a11 * r[1] - a12 * r[0]) / det for r in jac],
        ]
        return max(sum(abs(x) for x in row) for row in rows)
