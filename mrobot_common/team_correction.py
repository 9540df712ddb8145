"""The team estimate as a correction of odometry (a map->odom transform).

``R<id>_TEAM_POSE`` (team_pose_t, about 1 Hz, no velocities) gives a robot's pose in
the common frame at the time of its latest node.  For each robot this keeps the
latest correction

    T = team_pose (+) inverse(odometry pose at the team pose's utime)

(the odometry pose interpolated from the recent ``R<id>_STATE`` history) and the
pose used is ``T (+) latest odometry pose``: odometry's 10 Hz detail, the team
estimate's frame and drift-free position.  A robot has no pose until its first team
pose matches its odometry history; a team pose whose utime lies outside that history
is counted (``unmatched``) and leaves the correction as it was.  A correction older
than ``stale_s`` (default 5 s) is still used, but :meth:`stale` says so.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

STALE_S = 5.0
HISTORY_S = 10.0


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def compose(a, b):
    """a (+) b for SE(2) poses (x, y, theta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap(a[2] + b[2]))


def inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), wrap(-a[2]))


@dataclass
class _Robot:
    utimes: list = field(default_factory=list)     # odometry history, utime ascending
    poses: list = field(default_factory=list)
    T: tuple | None = None                          # correction odometry -> common frame
    team_utime: int = 0
    received_at: float | None = None                # monotonic receive time of T's team pose


class TeamCorrection:
    def __init__(self, stale_s: float = STALE_S, history_s: float = HISTORY_S):
        self.stale_s = stale_s
        self.history_us = int(history_s * 1e6)
        self.robots: dict[int, _Robot] = {}
        self.applied = 0            # team poses turned into a correction
        self.unmatched = 0          # team poses with no odometry at their utime

    def odometry(self, rid: int, utime: int, pose) -> None:
        """One odometry reading; an older utime than the newest held is ignored."""
        r = self.robots.setdefault(rid, _Robot())
        if r.utimes and utime <= r.utimes[-1]:
            if utime == r.utimes[-1]:
                r.poses[-1] = tuple(pose)
            return
        r.utimes.append(int(utime))
        r.poses.append(tuple(pose))
        cut = bisect.bisect_left(r.utimes, utime - self.history_us)
        if cut:
            del r.utimes[:cut], r.poses[:cut]

    def odometry_at(self, rid: int, utime: int):
        """The odometry pose at ``utime``, linearly interpolated; None outside the history."""
        r = self.robots.get(rid)
        if r is None or not r.utimes or not r.utimes[0] <= utime <= r.utimes[-1]:
            return None
        k = bisect.bisect_left(r.utimes, utime)
        if r.utimes[k] == utime:
            return r.poses[k]
        t0, t1 = r.utimes[k - 1], r.utimes[k]
        a, b = r.poses[k - 1], r.poses[k]
        f = (utime - t0) / (t1 - t0)
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]),
                wrap(a[2] + f * wrap(b[2] - a[2])))

    def team(self, rid: int, utime: int, pose, now: float) -> bool:
        """A team pose: new correction if the odometry at its utime is known."""
        odo = self.odometry_at(rid, utime)
        if odo is None:
            self.unmatched += 1
            return False
        r = self.robots[rid]
        r.T = compose(tuple(pose), inverse(odo))
        r.team_utime, r.received_at = int(utime), now
        self.applied += 1
        return True

    def pose(self, rid: int, odo):
        """The corrected pose of odometry reading ``odo``; None before the first correction."""
        r = self.robots.get(rid)
        if r is None or r.T is None:
            return None
        return compose(r.T, odo)

    def stale(self, rid: int, now: float) -> bool:
        r = self.robots.get(rid)
        return r is not None and r.received_at is not None and now - r.received_at > self.stale_s

    def reset(self, rid: int) -> None:
        """The robot's odometry restarted (a new frame): drop its history and correction."""
        self.robots.pop(rid, None)
