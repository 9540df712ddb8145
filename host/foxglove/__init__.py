"""``python -m host.foxglove``: the live team in Foxglove (a read-only WebSocket bridge)."""
