"""An LCM log of an in-process rig run (:class:`sim.rmmt.rig.Rig`), as ``lcm-logger``
would write it: every message on the rig's bus whose channel matches, stamped with the
rig's clock when it is handled (its receive time), written with ``lcm.EventLog``.

``record_scan`` runs one scripted scan start to stop and keeps its log and dataset
(the process-replay input of ``host/replay/rmmt_spec.py``, the scan-metrics tests).
"""
from __future__ import annotations

import re
from pathlib import Path

import lcm

import lcmtypes
from sim.rmmt.rig import Rig

C = lcmtypes.rmmt_cmd_t


class RigLogger:
    """Subscribes to ``channels`` (a regex, LCM's full-match) on the rig's bus."""

    def __init__(self, rig: Rig, path, channels: str = ".*"):
        self.rig = rig
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.log = lcm.EventLog(str(self.path), "w", overwrite=True)
        self.rx = re.compile(channels)
        self.events = 0
        self.sub = rig.lc.subscribe(".*", self._on)

    def _on(self, ch, data):
        if self.rx.fullmatch(ch):
            self.log.write_event(self.rig.clock.utime(), ch, data)
            self.events += 1

    def close(self):
        if self.log is not None:
            self.rig.lc.unsubscribe(self.sub)
            self.log.close()
            self.log = None


def record_scan(workdir, log_path, commands, channels: str = ".*", scan_name: str = "replay",
                tail_s: float = 1.0, setup=None, **rig_kw) -> dict:
    """A scan on a fresh rig: START ``scan_name``, each of ``commands`` (``[(code,
    fields)]``) until the daemon reports it done, STOP, ``tail_s`` more seconds.
    ``setup(rig)`` runs first (faults of the simulated box...).
    Returns ``{"log", "dataset", "events", "samples", "sim_s"}``."""
    rig = Rig(workdir, **rig_kw)
    rec = RigLogger(rig, log_path, channels)
    try:
        if setup is not None:
            setup(rig)
        rig.wait_ready()
        rig.do(C.CMD_START, argument=scan_name, timeout=5)
        for code, fields in commands:
            rig.do(code, **fields)
        rig.do(C.CMD_STOP, timeout=10)
        rig.run(tail_s)
        return {"log": str(rec.path), "dataset": rig.dataset_path, "events": rec.events,
                "samples": len(rig.samples), "sim_s": round(rig.clock.monotonic(), 3)}
    finally:
        rec.close()
        rig.close()
