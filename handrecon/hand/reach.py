"""Where the hand model lets each fingertip marker be: the hand's constraints, stated once.

After the start pose every finger has a base B_f and three phalanges of u_f mm
(configs/hand.yaml). What follows from that (thesis 3.2.3, SPEC "Hand model"):

* **Reach.** A fingertip marker's centre lies within 3 u_f of its base: further is a
  different object.
* **Plane.** Index to little finger move in their own (z_H, y_H) plane through the base
  (the thesis's no-sideways-motion model), inside the solution space of thesis Fig. 3.7
  (the curled finger cannot pass behind its base, nor bend backwards much).
* **Thumb.** Its tip lies between u and 3 u from its base (three equal links), and no
  further round from the start pose's thumb direction than its base joint swings
  (:func:`thumb_excess`).
* **Palm markers** sit on the palm: where the palm's pose puts them.

Each is tested with a margin (:class:`ReachConfig`): the marker's own measurement error
(1 px of disparity is ~5 mm of depth at 45 cm), the start pose's error in the bases and
phalanx lengths, real fingers spreading sideways a little, and the uncertainty of the
palm's pose when the hand moves (the caller adds it as ``slack_mm``).

The same set, projected into each view, bounds where a lost marker is searched for
(:meth:`HandReach.region_points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from handrecon.core.numeric import floats3
from handrecon.hand.finger_ik import clamp_to_solution_space
from handrecon.hand.model import HandModel


@dataclass(frozen=True)
class ReachConfig:
    """Margins of the hand's constraints, mm.

    margin_mm: beyond the finger's reach and its solution space; plane_mm: off the
    finger's plane (fingers spread a little, the thesis's model does not).
    """

    margin_mm: float = 15.0
    plane_mm: float = 18.0
    # The thumb's base (CMC) joint swings it about 50-60 degrees in each of its two ways
    # (flexion-extension, abduction-adduction) in all, so a straight thumb points at most
    # about this far from any direction it held in the start pose.
    thumb_cone_deg: float = 60.0


@dataclass(frozen=True)
class HandReach:
    """The reachable set of each finger's tip at the hand's current pose.

    bases: finger -> (3,) mm, left camera frame; axes: (3, 3) whose columns are x_H, y_H,
    z_H in the left camera frame (the hand frame at this pose); model: phalanx lengths;
    slack_mm: extra margin for what is uncertain about the pose (a moving palm).
    """

    model: HandModel
    bases: dict[str, np.ndarray]
    axes: np.ndarray
    config: ReachConfig = ReachConfig()
    slack_mm: float = 0.0
    # Palm markers: name -> (3,) mm, camera frame, where the palm's pose puts them (they
    # sit on the palm: their reachable set is that point).
    fixed: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Plain floats for the per-candidate test (numpy's per-call cost on 3-vectors is
        # ~10x the arithmetic): each base, and the axes as rows of the camera-to-H map.
        object.__setattr__(self, "_b", {f: tuple(float(c) for c in b) for f, b in self.bases.items()})
        object.__setattr__(self, "_ax", tuple(tuple(float(c) for c in col) for col in np.asarray(self.axes, float).T))

    def excess(self, finger: str, X) -> float:
        """mm by which point ``X`` (3,) (left camera frame; an array or three floats) lies
        outside ``finger``'s reachable set (0 inside; compare with :meth:`allowance`)."""
        if finger in self.fixed:
            return float(np.linalg.norm(np.asarray(X, float) - self.fixed[finger]))
        u = self.model.phalanx_mm[finger]
        bx, by, bz = self._b[finger]
        px, py, pz = floats3(X)
        dx, dy, dz = px - bx, py - by, pz - bz
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._ax
        x, y, z = a0 * dx + a1 * dy + a2 * dz, b0 * dx + b1 * dy + b2 * dz, c0 * dx + c1 * dy + c2 * dz
        if finger == "thumb":
            return thumb_excess(u, x, y, z, self.model.thumb_direction, self.config.thumb_cone_deg)
        return _off_plane(_in_plane(u, y, z), x, self.config)

    @property
    def allowance(self) -> float:
        """mm of :meth:`excess` still inside the set with its margins."""
        return self.config.margin_mm + self.slack_mm

    def admits(self, finger: str, X: np.ndarray) -> bool:
        """Whether the hand allows ``finger``'s marker at ``X`` (3,) mm, camera frame."""
        return self.excess(finger, X) <= self.allowance

    def region_points(self, finger: str) -> np.ndarray:
        """(K, 3) mm, camera frame: points spanning the finger's reachable set with its
        margins, for projecting a search region."""
        if finger in self.fixed:
            g = self.allowance * np.linspace(-1.0, 1.0, 3)
            return self.fixed[finger] + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        u = self.model.phalanx_mm[finger]
        P = _region_in_h(round(u, 3), finger == "thumb", round(self.allowance, 1), self.config,
                         tuple(self.model.thumb_direction))
        return self.bases[finger] + P @ self.axes.T


def thumb_excess(u: float, x: float, y: float, z: float, direction: tuple[float, float, float],
                 cone_deg: float) -> float:
    """mm by which a thumb tip at H coordinates (x, y, z) relative to its base lies outside
    its reachable set: the shell u <= d <= 3 u (thesis Fig. 3.11), and the cone its pose
    allows about ``direction`` (unit (3,), the start pose's straight thumb in H).

    A straight thumb (d = 3 u) points along its first link, which the base joint keeps
    within ``cone_deg`` of the start direction; a bent one reaches further round by the
    angle between its first link and the chord to the tip, which the outer-most pose
    (:mod:`.thumb_ik`: O, P1, P2, T an isosceles trapezoid) gives as
    atan2(sqrt(u^2 - a^2), a), a = (d - u) / 2: 0 degrees straight, 60 at d = 2 u.
    Beyond the cone the excess is the tip's distance from it, d sin(angle over)."""
    d = math.sqrt(x * x + y * y + z * z)
    shell = max(0.0, d - 3.0 * u, u - d)
    if d <= u:
        return shell  # folded onto its base: any direction
    a = 0.5 * (d - u)
    bend = math.atan2(math.sqrt(max(u * u - a * a, 0.0)), a)
    tx, ty, tz = direction
    c = max(-1.0, min(1.0, (x * tx + y * ty + z * tz) / d))
    over = math.acos(c) - math.radians(cone_deg) - bend
    if over <= 0.0:
        return shell
    return max(shell, d * math.sin(min(over, 0.5 * math.pi)))


def _in_plane(u: float, y: float, z: float) -> float:
    """mm from a finger's tip at H coordinates (., y, z) relative to its base to the
    finger's solution space (thesis Fig. 3.7) in its plane: in-plane (a, b) = (z_H, y_H)
    in phalanx units (the plane's normal is x_H)."""
    a, b = z / u, y / u
    ca, cb, _ = clamp_to_solution_space(a, b)
    return u * math.hypot(a - ca, b - cb)


def _off_plane(in_plane: float, x: float, config: ReachConfig) -> float:
    """A finger's excess from its in-plane distance and its H x (off its plane)."""
    # Both margins are allowances of their own: off-plane distance is judged against
    # the plane margin, in-plane distance against the reach margin.
    off = max(0.0, abs(x) - config.plane_mm)
    return math.hypot(in_plane, off * config.margin_mm / max(config.plane_mm, 1e-9))


@lru_cache(maxsize=64)
def _region_in_h(u: float, thumb: bool, allowance: float, config: ReachConfig,
                 thumb_dir: tuple[float, float, float], n: int = 9) -> np.ndarray:
    """(K, 3) mm in H relative to the base: a grid over the box holding the reachable set
    of a finger (phalanx ``u`` mm; the thumb's start direction ``thumb_dir``, unit, in H)
    with ``allowance`` mm of margin, kept where inside. The set is fixed in the hand
    frame, so one grid serves every frame and pose."""
    reach = 3.0 * u + allowance
    g = np.linspace(-1.0, 1.0, n)
    if thumb:
        xs = ys = zs = reach * g
    else:
        xs = (config.plane_mm + allowance) * np.array([-1.0, 0.0, 1.0])
        ys = zs = reach * g
    P = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    # HandReach.excess's test with the base at 0 and the identity for axes (the grid's
    # points are H coordinates themselves). The grid changes with the allowance (the
    # palm's uncertainty), so a moving hand makes it anew often.
    if thumb:
        keep = np.array([thumb_excess(u, a, b, c, thumb_dir, config.thumb_cone_deg) <= allowance
                         for a, b, c in P.tolist()])
    else:
        # A finger's in-plane distance depends on (y, z) alone: once per grid column.
        plane = {(b, c): _in_plane(u, b, c) for b in ys.tolist() for c in zs.tolist()}
        keep = np.array([_off_plane(plane[(b, c)], a, config) <= allowance for a, b, c in P.tolist()])
    return P[keep] if keep.any() else np.zeros((1, 3))
