"""How a scanner command can end other than done."""
from __future__ import annotations


class StepFailed(Exception):
    """A command could not complete (the intent stays pending; RESUME retries)."""


class Blocked(Exception):
    """A move was stopped by an obstacle; ``tile`` is where the obstacle is."""

    def __init__(self, what: str, tile=None):
        super().__init__(what)
        self.tile = tile
