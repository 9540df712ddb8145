"""The thermal scanner's operator-command vocabulary (``rmmt_cmd_t``): command codes by
group, the command words of ``send`` and the console, the thesis console's keys (Ch.
5.2.3), and :func:`make` for a command ready to sign.

Shared by the acquisition daemon (``onboard.rmmt_daq``, which also judges each command:
``onboard/rmmt_daq/commands.py``), its senders (the console, the autonomous scan of
``host.rmmt``, ``onboard.rmmt_daq send``) and the simulated rig, so it lives in
``mrobot_common``.
"""
from __future__ import annotations

import lcmtypes

C = lcmtypes.rmmt_cmd_t

ACQUISITION = frozenset({C.CMD_FORWARD, C.CMD_BACKWARD, C.CMD_ACQUIRE})
TURNS = frozenset({C.CMD_TURN_LEFT, C.CMD_TURN_RIGHT})
NUDGES = frozenset({C.CMD_NUDGE_LEFT, C.CMD_NUDGE_RIGHT, C.CMD_NUDGE_FORWARD, C.CMD_NUDGE_BACKWARD})
#: one tile without acquisition (moving through a tile already scanned)
THROUGH = frozenset({C.CMD_MOVE_FORWARD, C.CMD_MOVE_BACKWARD})
#: commands that move the cart to the next tile along its heading
TILE_MOVES = frozenset({C.CMD_FORWARD, C.CMD_BACKWARD}) | THROUGH
FORWARDS = frozenset({C.CMD_FORWARD, C.CMD_MOVE_FORWARD})
ADJUSTMENT = TURNS | NUDGES | THROUGH
MOTION = ACQUISITION | ADJUSTMENT
SESSION = frozenset({C.CMD_START, C.CMD_PAUSE, C.CMD_RESUME, C.CMD_STOP, C.CMD_SET_TILE})
KNOWN = MOTION | SESSION | {C.CMD_NOP}

#: command word -> code; the first word of each is its name, the thesis key follows
WORDS = {
    "forward": C.CMD_FORWARD, "f": C.CMD_FORWARD,
    "backward": C.CMD_BACKWARD, "b": C.CMD_BACKWARD,
    "acquire": C.CMD_ACQUIRE, "a": C.CMD_ACQUIRE,
    "move-forward": C.CMD_MOVE_FORWARD, "move-backward": C.CMD_MOVE_BACKWARD,
    "turn-left": C.CMD_TURN_LEFT, "l": C.CMD_TURN_LEFT,
    "turn-right": C.CMD_TURN_RIGHT, "r": C.CMD_TURN_RIGHT,
    "nudge-left": C.CMD_NUDGE_LEFT, "left": C.CMD_NUDGE_LEFT,
    "nudge-right": C.CMD_NUDGE_RIGHT, "right": C.CMD_NUDGE_RIGHT,
    "nudge-forward": C.CMD_NUDGE_FORWARD, "up": C.CMD_NUDGE_FORWARD,
    "nudge-backward": C.CMD_NUDGE_BACKWARD, "down": C.CMD_NUDGE_BACKWARD,
    "start": C.CMD_START, "pause": C.CMD_PAUSE, "resume": C.CMD_RESUME, "stop": C.CMD_STOP,
    "set-tile": C.CMD_SET_TILE, "nop": C.CMD_NOP,
}
NAMES = {}
for _w, _c in WORDS.items():
    NAMES.setdefault(_c, _w)
#: the thesis console's keys (Ch. 5.2.3) -> command
KEYS = {"f": C.CMD_FORWARD, "b": C.CMD_BACKWARD, "l": C.CMD_TURN_LEFT, "r": C.CMD_TURN_RIGHT,
        "ArrowLeft": C.CMD_NUDGE_LEFT, "ArrowRight": C.CMD_NUDGE_RIGHT,
        "ArrowUp": C.CMD_NUDGE_FORWARD, "ArrowDown": C.CMD_NUDGE_BACKWARD}


def name(code: int) -> str:
    return NAMES.get(code, f"command {code}")


def code_of(word: str) -> int:
    try:
        return WORDS[word.strip().lower()]
    except KeyError:
        raise ValueError(f"unknown command {word!r} (known: {', '.join(sorted(WORDS))})") from None


def make(command: int, robot_id: int, seq: int, sender: str = "", utime: int = 0, **fields):
    """An ``rmmt_cmd_t`` (unsigned) ready to publish."""
    m = C()
    m.utime = utime
    m.seq = seq
    m.robot_id = robot_id
    m.command = command
    m.auth.sender_id = sender
    for k, v in fields.items():
        setattr(m, k, v)
    return m
