"""A simulated SLCAN (Lawicel ASCII) USB-CAN adapter on a pty, with a CAN bus behind it.

What a host's SLCAN driver (python-can's ``slcan`` interface) sends, one command per
CR-terminated line, and what the adapter answers (CR = OK, BEL = error):

=================  ===============================  =====================
command            meaning                          answer
=================  ===============================  =====================
``Sn``             standard bit rate n = 0..8       CR
``sxxyy``          BTR0/BTR1 bit timing             CR
``Yn``             CAN FD data bit rate             CR
``O`` / ``L``      open the channel (listen only)   CR
``C``              close the channel                CR
``tIIILdd..``      send a standard frame            ``z`` CR
``TIIIIIIIILdd..``  send an extended frame          ``Z`` CR
``rIIIL``          standard remote frame            ``z`` CR
``dIIIL..``        CAN FD frame (``b``: with BRS)   ``z`` CR
``V`` / ``N``      version / serial number          ``V1013`` / ``NSIM1``
``F``              status flags                     ``F00``
``Zn``             time stamps off/on               CR
=================  ===============================  =====================

Frames from the bus reach the host as ``tIIILdd..`` (``dIIIL..`` for FD) while the
channel is open. Sending while closed, or a malformed command, answers BEL.
The adapter's bus is a list of nodes (here the data board's I/O node).
"""
from __future__ import annotations

import logging

from sim.ptyport import LinePort

log = logging.getLogger(__name__)

FD_LEN = {9: 12, 10: 16, 11: 20, 12: 24, 13: 32, 14: 48, 15: 64}
LEN_FD = {v: k for k, v in FD_LEN.items()}
OK, ERR = b"\r", b"\a"


def _dlc_len(ch: str, fd: bool) -> int:
    code = int(ch, 16)
    if code <= 8:
        return code
    if not fd:
        raise ValueError("classic DLC > 8")
    return FD_LEN[code]


class SlcanAdapter(LinePort):
    terminator = b"\r"

    def __init__(self, nodes, link_name: str | None = None):
        super().__init__(link_name, max_line=4096)
        self.nodes = list(nodes)
        self.open = False
        self.listen_only = False
        self.timestamps = False
        self.bitrate_code = None
        self.commands = 0
        self.errors = 0
        self.frames_to_bus = 0
        self.frames_to_host = 0

    def on_line(self, line: bytes, now: float):
        line = line.lstrip(b"\n")
        if line:
            self.port.write(self._command(line.decode("ascii", "replace"), now))

    def on_overlong(self):                          # garbage without a CR
        self.errors += 1

    def after_input(self, now: float):
        self.pump(now)

    def _command(self, cmd: str, now: float) -> bytes:
        self.commands += 1
        c = cmd[0]
        try:
            if c == "S" and len(cmd) == 2 and cmd[1] in "012345678":
                self.bitrate_code = cmd[1]
                return OK
            if c in "sY":
                return OK
            if c in "OL":
                self.open, self.listen_only = True, c == "L"
                return OK
            if c == "C":
                self.open = False
                return OK
            if c == "V":
                return b"V1013\r"
            if c == "N":
                return b"NSIM1\r"
            if c == "F":
                return b"F00\r"
            if c == "Z" and len(cmd) == 2:
                self.timestamps = cmd[1] == "1"
                return OK
            if c in "tTrRdDbB":
                return self._frame(cmd, now)
        except (ValueError, KeyError, IndexError) as e:
            log.debug("bad SLCAN command %r: %s", cmd, e)
        self.errors += 1
        return ERR

    def _frame(self, cmd: str, now: float) -> bytes:
        if not self.open or self.listen_only:
            self.errors += 1
            return ERR
        c = cmd[0]
        ext = c in "TRDB"
        idlen = 8 if ext else 3
        cid = int(cmd[1:1 + idlen], 16)
        fd = c in "dDbB"
        n = _dlc_len(cmd[1 + idlen], fd)
        payload = cmd[2 + idlen:]
        remote = c in "rR"
        data = b"" if remote else bytes.fromhex(payload[:2 * n])
        if not remote and len(data) != n:
            raise ValueError("payload shorter than its DLC")
        if (cid > 0x7FF and not ext) or cid > 0x1FFFFFFF:
            raise ValueError("identifier out of range")
        self.frames_to_bus += 1
        if not ext and not remote:
            for node in self.nodes:
                node.handle(cid, data, now)
        return b"Z\r" if ext else b"z\r"

    def pump(self, now: float):
        """Let the nodes run to ``now`` and forward what they sent to the host."""
        for node in self.nodes:
            node.advance(now)
            for cid, data in node.take_outbox():
                if not self.open:
                    continue
                if len(data) <= 8:
                    line = f"t{cid:03X}{len(data):d}{data.hex().upper()}"
                else:
                    line = f"d{cid:03X}{LEN_FD[len(data)]:X}{data.hex().upper()}"
                if self.timestamps:
                    line += f"{int(now * 1000) % 60000:04X}"
                self.port.write(line.encode() + b"\r")
                self.frames_to_host += 1


class VirtualCanPort:
    """The same nodes on an in-process python-can virtual bus (tests)."""

    def __init__(self, nodes, channel: str):
        import can
        self.nodes = list(nodes)
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.frames_to_bus = 0

    def poll(self, now: float):
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            if msg.is_extended_id or msg.is_remote_frame:
                continue
            self.frames_to_bus += 1
            for node in self.nodes:
                node.handle(msg.arbitration_id, bytes(msg.data), now)
        self.pump(now)

    def pump(self, now: float):
        import can
        for node in self.nodes:
            node.advance(now)
            for cid, data in node.take_outbox():
                self.bus.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False,
                                          is_fd=len(data) > 8))

    def close(self):
        self.bus.shutdown()
