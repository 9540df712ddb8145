"""The scanner's timing and tolerance settings (the daemon's command line fills them)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ScanSettings:
    settle_s: float = 3.0              # thesis: 3 s at each tile before triggering
    trigger_s: float = 2.0             # thesis: the handler's 2 s high level
    premature_below_s: float = 3.0     # samples settled for less are flagged
    nudge_m: float = 0.05
    nudge_deg: float = 5.0
    queue_len: int = 8
    snap_tolerance_m: float = 0.2      # cart this close to the target tile's centre
    scan_wait_s: float = 4.0           # trigger to a new box scan
    drain_timeout_s: float = 30.0     # the board plays a movement's pulses (NI: 50 cycles/s)
    count_wait_s: float = 2.0         # then the box's counts must equal the target
    rest_wait_s: float = 5.0          # the robot at rest before the trigger
    auto_resume: bool = False
