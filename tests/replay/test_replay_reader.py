"""The streaming log reader against what lcm.EventLog and lcm-logger write, and against
damage: truncation at every byte, broken sync words and lengths, garbage, non-logs."""
import random
import signal
import struct
import subprocess
import time
import tracemalloc
from pathlib import Path

import lcm
import pytest
from hypothesis import given, settings, strategies as st

import lcmtypes
from host.replay import logread

T0 = 1_700_000_000_000_000


def _state(i, rid=1):
    m = lcmtypes.robot_state_t()
    m.utime, m.seq, m.robot_id, m.x_m = T0 + i * 100_000, i, rid, 0.01 * i
    m.n_sonar, m.sonar_id, m.sonar_range_m = 2, [0, 1], [1.5, 2.5]
    return m.encode()


def write_log(path, n=50, channels=("R1_STATE", "R2_STATE")):
    log = lcm.EventLog(str(path), "w", overwrite=True)
    evs = []
    for i in range(n):
        ch = channels[i % len(channels)]
        data = _state(i, int(ch[1]))
        log.write_event(T0 + i * 1000, ch, data)
        evs.append((i, T0 + i * 1000, ch, data))
    log.close()
    return evs


def read(path, chunk=logread.CHUNK, stats=None):
    stats = stats if stats is not None else logread.ReadStats()
    return [(e.eventnum, e.timestamp, e.channel, e.data)
            for e in logread.raw_events(path, stats, chunk=chunk)], stats


@pytest.mark.parametrize("chunk", [7, 64, 1000, logread.CHUNK])
def test_reads_what_eventlog_writes_at_any_chunk_size(tmp_path, chunk):
    path = tmp_path / "a.lcmlog"
    written = write_log(path)
    got, st = read(path, chunk)
    assert got == written
    by_lcm = [(e.eventnum, e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(path))]
    assert by_lcm == written
    assert st.events == 50 and not st.damaged and st.file_bytes == path.stat().st_size


def test_record_offsets_point_at_records(tmp_path):
    path = tmp_path / "a.lcmlog"
    write_log(path, 10)
    raw = path.read_bytes()
    for e in logread.raw_events(path):
        assert raw[e.offset:e.offset + 4] == b"\xed\xa1\xda\x01"


def test_lcm_logger_writes_what_eventlog_and_the_reader_read(tmp_path, udpm_url):
    """The real recorder (lcm-logger from the lcm wheel) on the isolated bus: its file
    reads the same with lcm.EventLog and with our reader, and rewriting its events with
    lcm.EventLog gives the same bytes."""
    # the recorder itself, not the wheel's Python wrapper script around it: a SIGINT that
    # reached the wrapper while it was starting the binary left the binary running
    logger = Path(lcm.LCM_BIN_DIR) / "lcm-logger"
    path = tmp_path / "rec.lcmlog"
    proc = subprocess.Popen([str(logger), "--quiet", "--force", f"--lcm-url={udpm_url}",
                             "--channel=R[0-9]+_STATE", str(path)])
    try:
        lc = lcm.LCM(udpm_url)
        deadline = time.monotonic() + 60          # the recorder started and writing
        i = 0
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size == 0):
            lc.publish("R1_STATE", _state(i))
            i += 1
            time.sleep(0.05)
        for k in range(40):
            lc.publish(f"R{1 + k % 2}_STATE", _state(i + k, 1 + k % 2))
            time.sleep(0.005)
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)       # a loaded machine may be slow to schedule it
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
    by_lcm = [(e.eventnum, e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(path))]
    ours, st = read(path)
    assert len(by_lcm) >= 20 and ours == by_lcm and not st.damaged
    again = tmp_path / "again.lcmlog"
    log = lcm.EventLog(str(again), "w", overwrite=True)
    for _, ts, ch, data in by_lcm:
        log.write_event(ts, ch, data)
    log.close()
    assert again.read_bytes() == path.read_bytes()


def test_truncated_last_record_at_every_byte(tmp_path):
    path = tmp_path / "t.lcmlog"
    written = write_log(path, 4)
    raw = path.read_bytes()
    last = max(e.offset for e in logread.raw_events(path))
    for cut in range(last + 1, len(raw)):
        path.write_bytes(raw[:cut])
        got, st = read(path, chunk=16)
        assert got == written[:3], cut
        assert st.truncated and st.truncated_bytes == cut - last and st.resyncs == 0, cut


def test_broken_sync_word_skips_one_record_and_counts_it(tmp_path):
    path = tmp_path / "d.lcmlog"
    written = write_log(path, 20)
    offs = [e.offset for e in logread.raw_events(path)]
    raw = bytearray(path.read_bytes())
    raw[offs[5]:offs[5] + 4] = b"XXXX"
    path.write_bytes(bytes(raw))
    got, st = read(path, chunk=32)
    assert got == written[:5] + written[6:]
    assert st.resyncs == 1 and st.records_lost == 1 and st.bytes_skipped == offs[6] - offs[5]


def test_damaged_length_field_does_not_swallow_the_records_after_it(tmp_path):
    path = tmp_path / "l.lcmlog"
    written = write_log(path, 20)
    offs = [e.offset for e in logread.raw_events(path)]
    raw = bytearray(path.read_bytes())
    raw[offs[7] + 24:offs[7] + 28] = struct.pack(">I", 5000)      # data length 5000
    path.write_bytes(bytes(raw))
    got, st = read(path)
    assert got == written[:7] + written[8:]
    assert st.resyncs == 1 and st.records_lost == 1 and not st.truncated


def test_garbage_between_records_is_skipped(tmp_path):
    path = tmp_path / "g.lcmlog"
    written = write_log(path, 10)
    offs = [e.offset for e in logread.raw_events(path)]
    raw = path.read_bytes()
    junk = bytes(random.Random(3).getrandbits(8) for _ in range(3000)).replace(b"\xed", b"\x00")
    path.write_bytes(raw[:offs[4]] + junk + raw[offs[4]:])
    got, st = read(path, chunk=100)
    assert got == written and st.resyncs == 1 and st.bytes_skipped == len(junk)
    assert st.records_lost == 0


@pytest.mark.parametrize("content", [b"hello, this is a text file\n" * 40,
                                     b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8,
                                     bytes(random.Random(1).getrandbits(8) for _ in range(5000))])
def test_not_a_log_is_refused(tmp_path, content):
    path = tmp_path / "x.bin"
    path.write_bytes(content)
    with pytest.raises(logread.LogError, match="is not an LCM log"):
        read(path)


def test_empty_file_is_an_empty_log_and_a_folder_is_refused(tmp_path):
    path = tmp_path / "e.lcmlog"
    path.write_bytes(b"")
    got, st = read(path)
    assert got == [] and not st.damaged
    with pytest.raises(logread.LogError, match="folder"):
        read(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such log"):
        read(tmp_path / "none.lcmlog")


def test_seek_by_time_reads_only_the_window(tmp_path):
    path = tmp_path / "big.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    data = _state(0) + b"\0" * 400
    for i in range(20_000):
        log.write_event(T0 + i * 10_000, "R1_STATE", data)
    log.close()
    start, end = T0 + 50_123_456, T0 + 80_000_000        # 200 s of records
    off = logread.offset_at(path, start)
    size = path.stat().st_size
    first_in = 0.25 * size + 13 * size / 20_000                  # record 5013
    assert first_in - logread.CHUNK <= off < first_in             # within one bisection chunk
    rec = logread.record_at_or_after(path, off)
    assert rec.offset == off and rec.timestamp <= start
    got = [e.utime for e in logread.events(path, start_us=start, end_us=end, decode=False)]
    assert got == [T0 + i * 10_000 for i in range(20_000) if start <= T0 + i * 10_000 < end]


def test_memory_stays_flat_on_a_large_log(tmp_path):
    """Streaming: reading a 40 MB log holds a few MB, not the file."""
    path = tmp_path / "m.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    data = _state(0) + b"\0" * 2000
    for i in range(20_000):
        log.write_event(T0 + i, "R1_STATE", data)
    log.close()
    assert path.stat().st_size > 40e6
    tracemalloc.start()
    n = sum(1 for _ in logread.events(path))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == 20_000 and peak < 8e6, peak


def test_decoded_events_by_registry_type(tmp_path):
    path = tmp_path / "a.lcmlog"
    write_log(path, 6)
    log = lcm.EventLog(str(path), "w", overwrite=True)
    log.write_event(T0, "R1_STATE", _state(0))
    log.write_event(T0 + 1, "R1_STATE", b"\x01\x02broken")
    log.write_event(T0 + 2, "NOT_OURS", b"foreign")
    log.close()
    st = logread.ReadStats()
    evs = list(logread.events(path, st))
    assert [type(e.msg).__name__ for e in evs] == ["robot_state_t", "NoneType", "NoneType"]
    assert evs[0].robot_id == 1 and evs[0].msg.sonar_range_m == (1.5, 2.5)
    assert evs[0].data == _state(0)
    assert st.decode_errors == 1 and st.decode_errors_by_channel == {"R1_STATE": 1}
    assert st.unknown_channel == 1
    assert [e.channel for e in logread.events(path, only={"STATE"})] == ["R1_STATE", "R1_STATE"]
    assert [e.channel for e in logread.events(path, channel_regex="OURS")] == ["NOT_OURS"]


_NO_SYNC = st.binary(min_size=0, max_size=300).map(lambda b: b.replace(b"\xed", b"\x00"))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["R1_STATE", "R22_STATE", "X"]), _NO_SYNC),
                min_size=1, max_size=12),
       st.lists(st.tuples(st.integers(0, 10_000),
                          st.binary(min_size=1, max_size=40).map(
                              lambda b: b.replace(b"\xed", b"\x01"))), max_size=4),
       st.integers(0, 400), st.sampled_from([5, 64, 4096]))
def test_damage_never_crashes_and_intact_records_survive(tmp_path_factory, records, damage,
                                                         cut, chunk):
    """Overwritten bytes anywhere and a cut end: the reader raises nothing but LogError
    (and only when no record is intact), and every record whose bytes are untouched is
    read back."""
    path = tmp_path_factory.mktemp("p") / "h.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i, (ch, data) in enumerate(records):
        log.write_event(T0 + i, ch, data)
    log.close()
    spans = [(e.offset, e.offset + logread.HEADER + len(e.channel) + len(e.data),
              (e.eventnum, e.timestamp, e.channel, e.data)) for e in logread.raw_events(path)]
    raw = bytearray(path.read_bytes())
    hurt = []
    for pos, junk in damage:
        p = pos % len(raw)
        raw[p:p + len(junk)] = junk
        hurt.append((p, p + len(junk)))
    raw = raw[:max(1, len(raw) - cut)]
    path.write_bytes(bytes(raw))
    intact = [rec for a, b, rec in spans
              if b <= len(raw) and not any(x < b and a < y for x, y in hurt)]
    try:
        got, _ = read(path, chunk)
    except logread.LogError:
        assert not intact
        return
    assert [r for r in got if r in intact] == intact
    assert len(got) <= len(spans)
