"""The deck's measured attitude, tick by tick: forward kinematics kept warm.

Every tick the loop turns the measured actuator extensions into the deck's pitch and roll
(the telemetry's platform attitude, and what the supervisor's tilt checks use). From the
last tick's solution one Newton step is enough; this module takes that step inline, with
a full :meth:`PlatformKinematics.forward` as the fallback.
"""

from __future__ import annotations

import math

from engine.platform.kinematics import KinematicsError, PlatformKinematics


class ForwardSolver:
    """Forward kinematics kept warm from tick to tick: the measured attitude of the deck.

    ``solve`` takes one Newton step from the last solution. Newton converges
    quadratically — the error left after a step Δ is about M·Δ², with M = |ℓ''/2ℓ'| ≈ 0.25
    rad⁻¹ for the default deck — so when the step is below ``accept_rad`` (1e-4 rad: at
    most ~3e-9 rad = 2e-7° left; the deck moves at most 5e-5 rad a tick at 3°/s, an
    encoder count 2.5e-5 rad) the solution is taken; otherwise (the first call, a
    re-zeroed frame, a jump) it iterates to 1e-13 rad. Tested against
    :meth:`PlatformKinematics.forward`. If the extensions are unreachable (a broken
    sensor), ``solve`` returns ``None`` and keeps its last good attitude as the next guess.
    """

    def __init__(self, kinematics: PlatformKinematics, accept_rad: float = 1e-4) -> None:
        self.kin = kinematics
        self.accept_rad = accept_rad
        self.pitch_rad = 0.0
        self.roll_rad = 0.0
        self.iterations = 0
        self._jroll = 0.0
        self._warm = False

    def solve(self, extensions_m: tuple[float, ...]) -> tuple[float, float] | None:
        kin = self.kin
        consts = kin._consts
        if self._warm and len(extensions_m) == len(consts):
            # One Newton step from the last solution: PlatformKinematics._newton_step,
            # inlined (this runs every tick; the tests check both agree).
            pitch = self.pitch_rad
            jroll = self._jroll
            cp, sp = math.cos(pitch), math.sin(pitch)
            cr, sr = math.cos(jroll), math.sin(jroll)
            a11 = a12 = a22 = g1 = g2 = 0.0
            for (ax, ay, az, bx, by, bz, r), e in zip(consts, extensions_m, strict=True):
                u = sr * ay + cr * az
                w = cr * ay - sr * az
                qx = cp * ax - sp * u
                qz = sp * ax + cp * u
                px = qx - bx
                py = w - by
                pz = qz - bz
                ell = math.sqrt(px * px + py * py + pz * pz)
                f = ell - r - e
                jt = (pz * qx - px * qz) / ell
                jr = (w * (pz * cp - px * sp) - py * u) / ell
                a11 += jt * jt
                a12 += jt * jr
                a22 += jr * jr
                g1 += jt * f
                g2 += jr * f
            det = a11 * a22 - a12 * a12
            if det > 1e-30:
                dp = (a12 * g2 - a22 * g1) / det
                dr = (a12 * g1 - a11 * g2) / det
                acc = self.accept_rad
                if -acc < dp < acc and -acc < dr < acc:
                    pitch += dp
                    jroll += dr
                    self.pitch_rad = pitch
                    self._jroll = jroll
                    self.roll_rad = roll = math.asin(math.cos(pitch) * math.sin(jroll))
                    self.iterations = 1
                    return pitch, roll
        try:
            pitch, roll, it = kin.forward(extensions_m, (self.pitch_rad, self.roll_rad))
        except KinematicsError:
            self._warm = False
            return None
        jroll = kin.joint_roll(pitch, roll)
        self.pitch_rad, self.roll_rad, self._jroll = pitch, roll, jroll
        self.iterations = it
        self._warm = True
        return pitch, roll
