"""Who may command what: one controller per resource, everyone else watches.

The thesis's console was the "hyper-terminal" of one robot (Ch. 5.2.3): one
operator, one tele-operator. With a web console several pages may be open at
once, so every commandable thing is a *resource* ("team" for the stop-all's
release, "scanner:R3" for an RMMT cart) held by at most one page at a time.

Dead-man rule: the holder's page sends a heartbeat every ``heartbeat_s``; when
its socket closes, or no heartbeat arrives within ``timeout_s``, control is
taken away and the resource's ``on_lost`` action runs (it stops what the page
was driving). A voluntary release runs no action here (the console's core stops a
cart its operator releases); :meth:`handover` passes control to another connected page,
whose heartbeat the dead-man then watches.

Pure logic over an injected clock; the web layer calls :meth:`check` on a timer.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

log = logging.getLogger("host.console.control")

#: ``on_lost(resource, client_id, reason)``
LostAction = Callable[[str, str, str], None]


@dataclass
class Client:
    client_id: str
    name: str
    last_heartbeat: float
    holds: set[str] = field(default_factory=set)


class ControlArbiter:
    def __init__(self, clock, timeout_s: float = 1.0):
        if not timeout_s > 0:
            raise ValueError("timeout_s must be > 0")
        self.clock = clock
        self.timeout_s = timeout_s
        self.clients: dict[str, Client] = {}
        self.holders: dict[str, str] = {}
        self.actions: dict[str, LostAction] = {}
        self.deadman_fired = 0
        self.refused = 0

    # -- resources -------------------------------------------------------------
    def add_resource(self, resource: str, on_lost: LostAction) -> None:
        self.actions[resource] = on_lost

    def holder(self, resource: str) -> str | None:
        return self.holders.get(resource)

    def may_command(self, client_id: str, resource: str) -> bool:
        return self.holders.get(resource) == client_id

    # -- clients ---------------------------------------------------------------
    def connect(self, client_id: str, name: str = "") -> Client:
        c = Client(client_id, name or client_id, self.clock.monotonic())
        self.clients[client_id] = c
        return c

    def heartbeat(self, client_id: str) -> None:
        c = self.clients.get(client_id)
        if c is not None:
            c.last_heartbeat = self.clock.monotonic()

    def request(self, client_id: str, resource: str) -> tuple[bool, str | None]:
        """Take control of ``resource``; refused while another client holds it.

        Returns (granted, holder after the call)."""
        if resource not in self.actions:
            raise KeyError(f"unknown resource {resource!r}")
        c = self.clients.get(client_id)
        if c is None:
            raise KeyError(f"unknown client {client_id!r}")
        cur = self.holders.get(resource)
        if cur is not None and cur != client_id:
            self.refused += 1
            return False, cur
        self.holders[resource] = client_id
        c.holds.add(resource)
        c.last_heartbeat = self.clock.monotonic()
        return True, client_id

    def handover(self, client_id: str, resource: str, to: str) -> str | None:
        """The holder gives ``resource`` to the connected client ``to``, whose heartbeat
        the dead-man watches from now on. Returns None, or why not."""
        if self.holders.get(resource) != client_id:
            return f"you do not control {resource}"
        target = self.clients.get(to)
        if target is None or to == client_id:
            return f"no other page {to!r} is connected"
        self._drop(client_id, resource)
        self.holders[resource] = to
        target.holds.add(resource)
        target.last_heartbeat = self.clock.monotonic()
        return None

    def release(self, client_id: str, resource: str) -> bool:
        if self.holders.get(resource) != client_id:
            return False
        self._drop(client_id, resource)
        return True

    def disconnect(self, client_id: str) -> list[str]:
        """The client's socket closed: dead-man on everything it held."""
        c = self.clients.pop(client_id, None)
        if c is None:
            return []
        lost = sorted(c.holds)
        for r in lost:
            self._lose(client_id, r, "page closed")
        return lost

    def check(self) -> list[tuple[str, str]]:
        """Dead-man on every holder whose heartbeat is overdue; (resource, client) lost."""
        now = self.clock.monotonic()
        lost = []
        for cid, c in list(self.clients.items()):
            age = now - c.last_heartbeat
            if c.holds and age > self.timeout_s:
                for r in sorted(c.holds):
                    self._lose(cid, r, f"no heartbeat for {age:.1f} s")
                    lost.append((r, cid))
        return lost

    # -- internals ---------------------------------------------------------------
    def _drop(self, client_id: str, resource: str) -> None:
        self.holders.pop(resource, None)
        c = self.clients.get(client_id)
        if c is not None:
            c.holds.discard(resource)

    def _lose(self, client_id: str, resource: str, reason: str) -> None:
        if self.holders.get(resource) == client_id:
            self.holders.pop(resource, None)
        c = self.clients.get(client_id)
        if c is not None:
            c.holds.discard(resource)
        self.deadman_fired += 1
        log.warning("dead-man: %s lost control of %s (%s)", client_id, resource, reason)
        self.actions[resource](resource, client_id, reason)
