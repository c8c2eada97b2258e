"""Leader reference: a point moving along the way-point polyline at a cruise speed.

The AUV's thrust is forward only and its terminal speed is 12/mu1 = 80, so a
bare way-point goal makes it dash past; the reference instead moves at the
cruise speed (METHOD.md 13) and the fleet follows it. A sharp corner asks
for an instant change of heading no vehicle can follow, so each corner is
rounded by a circular arc of ``turn_radius`` tangent to both segments
(decisions D17; 0 keeps the corners sharp). Fleet coordinates are
(x, y, theta, v cos theta, v sin theta, thetadot).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class WaypointPath:
    """``arrival_rate`` k > 0 (1/s) slows the point down to the end as a vehicle coasting to rest
    under linear drag does: speed min(speed, k * remaining length), so it arrives at rest instead
    of stopping dead where a vehicle without brakes would overshoot (decisions D31)."""

    def __init__(self, waypoints, speed: float, t0: float = 0.0, turn_radius: float = 0.0,
                 arrival_rate: float | None = None):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
            raise ValueError(f"waypoints: expected at least two (x, y) rows, got shape {wp.shape}")
        seg = np.diff(wp, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        if np.any(lengths <= 0):
            raise ValueError("waypoints: consecutive way-points must differ")
        if not speed > 0:
            raise ValueError(f"speed: must be positive, got {speed}")
        if not turn_radius >= 0:
            raise ValueError(f"turn_radius: must be >= 0, got {turn_radius}")
        if arrival_rate is not None and not arrival_rate > 0:
            raise ValueError(f"arrival_rate: must be positive, got {arrival_rate}")
        self.arrival_rate = arrival_rate
        self.waypoints = wp
        self.speed = float(speed)
        self.t0 = float(t0)
        heading = np.arctan2(seg[:, 1], seg[:, 0])
        turn = np.angle(np.exp(1j * np.diff(heading)))  # signed heading change at each inner way-point
        cut = turn_radius * np.tan(np.abs(turn) / 2)  # tangent length of each fillet
        room = np.concatenate([[0.0], cut]) + np.concatenate([cut, [0.0]])
        if np.any(room > lengths + 1e-9):
            k = int(np.argmax(room - lengths))
            raise ValueError(f"turn_radius: {turn_radius} does not fit segment {k} ({lengths[k]:.3g} long)")
        # Pieces in arc length: lines (start point, heading) and arcs (centre, start heading, signed rate).
        self._pieces: list[tuple[str, float, float, np.ndarray, float, float]] = []
        s = 0.0
        start = wp[0]
        for k, th in enumerate(heading):
            end_cut = cut[k] if k < len(cut) else 0.0
            line = lengths[k] - (cut[k - 1] if k > 0 else 0.0) - end_cut
            self._pieces.append(("line", s, line, start, th, 0.0))
            s += line
            if k < len(cut) and turn[k] != 0 and turn_radius > 0:
                corner_in = start + line * np.array([np.cos(th), np.sin(th)])
                side = np.sign(turn[k])  # +1: left turn
                centre = corner_in + side * turn_radius * np.array([-np.sin(th), np.cos(th)])
                arc = turn_radius * abs(turn[k])
                self._pieces.append(("arc", s, arc, centre, th, side / turn_radius))
                s += arc
                start = wp[k + 1] + cut[k] * np.array([np.cos(heading[k + 1]), np.sin(heading[k + 1])])
            elif k + 1 < len(wp):
                start = wp[k + 1]
        self.length = s
        self.duration = s / self.speed
        # the arc length from which the arrival slows the point down (the whole path when short)
        self._slow_from = self.length if arrival_rate is None else max(0.0, self.length - self.speed / arrival_rate)

    def _arc_length(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and speed at times t."""
        tau = np.maximum(t - self.t0, 0.0)
        s = np.minimum(self.speed * tau, self.length)
        v = np.where(self.speed * tau < self.length, self.speed, 0.0)
        k = self.arrival_rate
        if k is not None:
            t1 = self._slow_from / self.speed
            rest0 = self.length - self._slow_from  # remaining length where slowing starts
            late = tau > t1
            rest = rest0 * np.exp(-k * (tau - t1))
            s = np.where(late, self.length - rest, np.minimum(s, self._slow_from))
            v = np.where(late, k * rest, self.speed)
        return s, v

    def remaining(self, t: float) -> float:
        """The path length left at time t."""
        return float(self.length - self._arc_length(np.atleast_1d(float(t)))[0][0])

    def __call__(self, t) -> np.ndarray:
        """Fleet coordinates at times ``t``, shape (len(t), 6); the end point is held at rest."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s, speed = self._arc_length(t)
        starts = np.array([p[1] for p in self._pieces])
        out = np.empty((len(t), 6))
        for i, (si, k) in enumerate(zip(s, np.clip(np.searchsorted(starts, s, side="right") - 1, 0, None),
                                        strict=True)):
            kind, s0, _, point, th0, curvature = self._pieces[k]
            ds = si - s0
            if kind == "line":
                th = th0
                pos = point + ds * np.array([np.cos(th), np.sin(th)])
            else:
                th = th0 + curvature * ds
                r = 1.0 / abs(curvature)
                side = np.sign(curvature)
                pos = point - side * r * np.array([-np.sin(th), np.cos(th)])
            v = speed[i]
            out[i] = (pos[0], pos[1], th, v * np.cos(th), v * np.sin(th), v * curvature)
        return out


def slot_approach(slot: np.ndarray, position: np.ndarray, dt: np.ndarray, cruise_speed: float,
                  rate: float) -> np.ndarray:
    """A straight run from ``position`` to where the slot trajectory ``slot`` (rows at times ``dt``
    from now) will be at its last row, at the slot's speed plus ``rate`` (1/s) times the gap, the
    relative speed a vehicle coasting at that rate sheds as the gap closes, at most the slot's or the
    cruise's speed more. A follower off its slot then points at it instead of along the leader's
    heading, which from ahead of the slot or beside it a vehicle without brakes or sideways thrust
    does not turn out of within a horizon: one coasted to rest for 33 s 40 m ahead of its slot
    (decisions D64). The run slows to its end as the vehicle coasts (D31): it arrives without the
    excess speed it cannot brake off (at a constant speed it overshot and circled its slot)."""
    gap = float(np.linalg.norm(slot[0, :2] - position))
    v_slot = float(np.hypot(*slot[-1, 3:5]))
    speed = v_slot + min(rate * gap, max(v_slot, cruise_speed))
    return WaypointPath([position, slot[-1, :2]], speed, arrival_rate=rate)(dt)


def path_approach(position: np.ndarray, heading: float, point: np.ndarray, left: float, path: WaypointPath,
                  radius: float, dt: np.ndarray) -> np.ndarray:
    """A run from ``position`` through the own path's ``point`` at the path's speed, at times ``dt``
    from now, slowing as the vehicle coasts only over the last of the way to the path's end, ``left``
    beyond the point (0: to the point). A vehicle that cannot brake or move sideways does not park
    beside a goal that points elsewhere (decisions D31), and one held up mid-path catches up at the
    path's speed: a run that slowed to the point itself, a leash ahead, crawled at the coast rate
    times the leash (1 m/s; D91, D94). Straight when the point is ahead of ``heading``; behind it,
    the run first turns on a circle of ``radius`` towards the point's side until it points at it: a
    straight run at pi from the heading left vehicles at rest at u = 0 a few metres from their goals
    (D95)."""
    ahead = np.asarray(point, dtype=float) - position
    h = np.array([np.cos(heading), np.sin(heading)])
    side = 1.0 if h[0] * ahead[1] - h[1] * ahead[0] >= 0 else -1.0  # +1: the point is on the left
    centre = position + side * radius * np.array([-h[1], h[0]])
    turn = 0.0  # the arc's angle
    if ahead @ h < 0 and radius > 0 and np.linalg.norm(point - centre) > 1.01 * radius:
        phi = np.linspace(0.0, 2 * np.pi, 721)  # up to where the arc's tangent points at the point
        th = heading + side * phi
        to = point - (centre + side * radius * np.column_stack([np.sin(th), -np.cos(th)]))
        aims = np.cos(th) * to[:, 0] + np.sin(th) * to[:, 1] >= 0.9999 * np.linalg.norm(to, axis=1)
        turn = float(phi[np.argmax(aims)])
    th_end = heading + side * turn
    start = centre + side * radius * np.array([np.sin(th_end), -np.cos(th_end)]) if turn else position
    line = np.asarray(point, dtype=float) - start
    far = max(float(np.linalg.norm(line)), 1e-9)
    u = line / far
    arc_len = radius * turn
    profile = WaypointPath([[0.0, 0.0], [arc_len + far + left, 0.0]], path.speed, arrival_rate=path.arrival_rate)(dt)
    s, v = profile[:, 0], profile[:, 3]
    ta = heading + side * np.minimum(s, arc_len) / max(radius, 1e-9)
    on_arc = s < arc_len
    d = np.maximum(s - arc_len, 0.0)[:, None]
    pos = np.where(on_arc[:, None], centre + side * radius * np.column_stack([np.sin(ta), -np.cos(ta)]), start + d * u)
    th = np.where(on_arc, ta, np.arctan2(u[1], u[0]))
    rate = np.where(on_arc, side * v / max(radius, 1e-9), 0.0)
    return np.column_stack([pos, th, v * np.cos(th), v * np.sin(th), rate])


def unwrap_heading(goal: np.ndarray, theta_now: float, column: int = 2) -> np.ndarray:
    """Shift goal headings by multiples of 2 pi to lie nearest ``theta_now``, continuous in time."""
    g = np.array(goal, dtype=float)
    th = np.unwrap(g[:, column])
    th += 2 * np.pi * np.round((theta_now - th[0]) / (2 * np.pi))
    g[:, column] = th
    return g


# An agent on its own path heads straight for the path's point when farther than this (m) from it
# at the path's end; within it, the path's end holds.
HOME_RADIUS = 0.25


class PathClock:
    """The time along an own path: reference time, unless the vehicle has fallen behind.

    A path moves at its speed whatever the vehicle does; a vehicle held up by
    its neighbours falls behind, its tracking cost grows with the gap until
    it outweighs the collision potential and the vehicle dashes through them.
    So the path's time is held at most ``leash`` (in distance) ahead of the
    vehicle's progress, the time of the path point nearest to it (searched
    forward only); when the vehicle is still farther than ``leash`` from that
    point its goal is a straight approach to it (decisions D31). A vehicle that
    keeps up within ``leash`` has its path time equal to the reference time.
    """

    SEARCH_STEP_S = 0.1

    def __init__(self, leash: float):
        if not leash > 0:
            raise ValueError(f"leash: must be positive, got {leash}")
        self.leash = leash
        self.progress = 0.0  # path time of the point nearest to the vehicle
        self.waiting = False
        self.left = np.inf  # the path length left at the path's time (m)

    def __call__(self, t: float, position: np.ndarray, path: WaypointPath) -> float:
        ahead = self.leash / path.speed
        cand = self.progress + np.arange(0.0, 4 * ahead + self.SEARCH_STEP_S, self.SEARCH_STEP_S)
        self.progress = float(cand[np.argmin(np.linalg.norm(path(cand)[:, :2] - position, axis=1))])
        tau = min(t, self.progress + ahead)
        self.waiting = bool(np.linalg.norm(path(tau)[0, :2] - position) > self.leash)
        return tau

    def goal(self, t: float, z0: np.ndarray, path: WaypointPath, dt: np.ndarray, radius: float,
             clear: Callable[[np.ndarray], bool]) -> np.ndarray:
        """The path at times ``dt`` from its time for a vehicle at ``z0`` (fleet coordinates), or a run
        from the vehicle through the path's point (path_approach, turning back on ``radius``) while it
        waits or once the path has ended for it: at its end, or with its nearest point there (one past
        it too), before the path's slowing point gets there (decisions D66). The run goes on beyond the
        point at the path's speed only where ``clear(point)`` (D94)."""
        tau = self(t, z0[:2], path)
        g = path(dt + tau)
        self.left = path.remaining(tau)
        left = path.remaining(max(tau, self.progress))
        if (self.waiting or left < HOME_RADIUS) and np.linalg.norm(g[0, :2] - z0[:2]) > HOME_RADIUS:
            # Head straight for the path's point: a vehicle without brakes or a sideways thrust cannot
            # park beside a goal that points elsewhere (decisions D31).
            g = path_approach(z0[:2], float(z0[2]), g[0, :2], left if clear(g[0, :2]) else 0.0, path, radius, dt)
        return g
