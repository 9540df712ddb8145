"""Is stop-all done? What the robots themselves report, not what the console sent.

A robot counts as stopped when its own ``R<id>_STATE`` is fresh and at rest
(|v| < :data:`REST_V`, |omega| < :data:`REST_W`), its ARCOS link is up, and its
receivers are not refusing the console's commands. The refusals come from the
receivers' ``R<id>_ARCOS_AUTH`` / ``R<id>_DAQ_AUTH`` (``auth_status_t``): a rejection
count that rose in the last :data:`REJECT_WINDOW_S` s with a last rejection naming
this console as the sender (an unsigned console beside a signed team: every stop is
refused while the robots drive on). And since a refusal is only known once a receiver
reports it (once a second), a robot is not stopped until each of its receivers has
reported at least :data:`REPORT_AFTER_S` s after the stop began: a robot that happened
to stand still when an unsigned stop was sent is not shown stopped before its receivers
could say they refuse it.
"""
from __future__ import annotations

from mrobot_common import channels

REST_V = 0.02            # m/s
REST_W = 0.05            # rad/s
REJECT_WINDOW_S = 2.0
REPORT_AFTER_S = 0.3     # a receiver's report this long after the stop began counts
REJECT_FIELDS = ("bad_mac", "unknown_key", "replayed", "stale", "unsigned_rejected", "malformed")


class StopCheck:
    def __init__(self, bus, clock, view, sender_id: str):
        self.clock = clock
        self.view = view
        self.sender = sender_id
        self.auth: dict[tuple[int, str], dict] = {}     # (robot, receiver) -> counts
        self.bad = 0
        self.since: float | None = None                 # when the stop began (monotonic)
        for name in ("ARCOS_AUTH", "DAQ_AUTH"):
            bus.subscribe(channels.get(name).regex(), self._on_auth)

    def _on_auth(self, ch, m):
        entry = channels.lookup(ch)
        rid = entry[1] if entry else None
        if rid is None or rid != m.robot_id:
            self.bad += 1
            return
        total = sum(getattr(m, f) for f in REJECT_FIELDS)
        key = (rid, m.receiver or ch)
        a = self.auth.get(key)
        now = self.clock.monotonic()
        if a is None:
            a = self.auth[key] = {"total": total, "rose": None}
        elif total > a["total"]:
            a["rose"] = now
        a.update(total=total, last=m.last_rejection, seen=now, verifying=m.mode == m.MODE_VERIFY)

    def stop_began(self) -> None:
        self.since = self.clock.monotonic()

    def stop_ended(self) -> None:
        self.since = None

    def _unreported(self, rid: int) -> str | None:
        """Why the robot's receivers have not yet said whether they took the stop."""
        if self.since is None:
            return None
        seen = [a["seen"] for (r, _), a in self.auth.items() if r == rid]
        if not seen:
            return "no receiver has reported on commands"
        if min(seen) < self.since + REPORT_AFTER_S:
            return "receivers not heard since the stop"
        return None

    def rejecting(self, rid: int) -> list[str]:
        """The refusals of this console's commands by the robot's receivers, recently."""
        now = self.clock.monotonic()
        out = []
        for (r, receiver), a in sorted(self.auth.items()):
            if r == rid and a["rose"] is not None and now - a["rose"] < REJECT_WINDOW_S \
                    and f"from {self.sender}" in (a.get("last") or ""):
                out.append(f"{receiver}: {a['last']}")
        return out

    def not_stopped(self, rid: int, stale_s: float) -> str | None:
        """Why robot ``rid`` is not known to be at rest (None: it is)."""
        s = self.view.robots.get(rid)
        now = self.clock.monotonic()
        why = []
        rej = self.rejecting(rid)
        if rej:
            why.append("command rejected (" + "; ".join(rej) + ")")
        elif (wait := self._unreported(rid)) is not None:
            why.append(wait)
        if s is None or s.state is None:
            why.append("no state heard")
        else:
            age = now - s.seen.get("state", now)
            if age > stale_s:
                why.append(f"state stale ({age:.1f} s old)")
            elif not (abs(s.state["v"]) < REST_V and abs(s.state["w"]) < REST_W):
                why.append(f"moving ({s.state['v']:+.2f} m/s, {s.state['w']:+.2f} rad/s)")
        link = (s.links.get("arcos") if s is not None else None) or None
        if link is not None and link["state"] != "up":
            why.append(f"no link (arcos {link['state']})")
        return "; ".join(why) or None

    def summary(self, ids, stale_s: float) -> dict:
        """``{"at_rest": [...], "not_stopped": [{"id", "why"}]}`` over ``ids``."""
        rest, bad = [], []
        for rid in ids:
            why = self.not_stopped(rid, stale_s)
            if why is None:
                rest.append(rid)
            else:
                bad.append({"id": rid, "why": why})
        return {"at_rest": rest, "not_stopped": bad}
