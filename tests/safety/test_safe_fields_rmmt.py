"""Every field of the RMMT operator command (rmmt_cmd_t) checked where it acts: NaN, +-inf,
1e308 and negative nudges, headings other than 0/90/180/270, tiles out of range, unknown
commands and unprintable scan names, validly signed, sent to the real acquisition daemon
driving the real arcosd and a simulated PatrolBot (sim.rmmt in-process rig, simulated
time). Ground truth (SIM_GROUND_TRUTH) shows no motion; every rejection is counted by
reason on R<id>_DAQ_CMD_CHECK and shown in rmmt_status_t; a valid nudge still moves."""
from __future__ import annotations

import math

import pytest

import lcmtypes
from mrobot_common import channels, cmdcheck
from sim.rmmt.rig import Rig
from team_rig import make_key

C = lcmtypes.rmmt_cmd_t
V_REST, W_REST = 0.02, 0.05


class Truth:
    def __init__(self, rig):
        self.peak_v = self.peak_w = 0.0
        self.n = 0
        self.check = None
        rig.op_bus.subscribe("SIM_GROUND_TRUTH", self._on_truth, lcmtypes.sim_ground_truth_t)
        rig.op_bus.subscribe(channels.channel("DAQ_CMD_CHECK", rig.robot_id), self._on_check,
                             lcmtypes.cmd_check_status_t)

    def _on_truth(self, ch, m):
        self.n += 1
        self.peak_v = max(self.peak_v, abs(m.v_mps[0]))
        self.peak_w = max(self.peak_w, abs(m.omega_radps[0]))

    def _on_check(self, ch, m):
        self.check = m

    def reset(self):
        self.peak_v = self.peak_w = 0.0
        self.n = 0


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rmmt_fields")
    r = Rig(tmp, key_file=make_key(tmp / "team.key"))
    r.truth = Truth(r)
    r.wait_ready()
    r.do(C.CMD_START, argument="fields", timeout=5)
    yield r
    r.close()


def bad_operator_commands():
    """(command, fields, expected reason key)."""
    out = []
    for field, code in (("nudge_m", C.CMD_NUDGE_FORWARD), ("nudge_deg", C.CMD_NUDGE_LEFT)):
        lo, hi = cmdcheck.RMMT_FIELDS[field]
        for bad in (math.nan, math.inf, -math.inf, 1e308, -1e308, -0.1):
            kind = "not finite" if not math.isfinite(bad) else f"out of range {lo:g}..{hi:g}"
            out.append((code, {field: bad}, f"rmmt_cmd_t.{field}: {kind}"))
        # a bad value in a field of another command is still a bad command
        out.append((C.CMD_FORWARD, {field: math.nan}, f"rmmt_cmd_t.{field}: not finite"))
    for h in (45, -90, 360, 32767, -32768):
        out.append((C.CMD_SET_TILE, {"tile_x": 1, "tile_y": 1, "heading_deg": h},
                    "rmmt_cmd_t.heading_deg: not 0, 90, 180 or 270"))
    for field in ("tile_x", "tile_y"):
        for bad in (2**31 - 1, -2**31):
            out.append((C.CMD_SET_TILE, {field: bad},
                        f"rmmt_cmd_t.{field}: out of range {-cmdcheck.TILE_MAX}..{cmdcheck.TILE_MAX}"))
    for code in (17, 99, 127, -1, -128):
        out.append((code, {}, "rmmt_cmd_t.command: unknown"))
    key = (f"rmmt_cmd_t.argument: not a printable name of at most {cmdcheck.ARGUMENT_MAX_LEN} "
           "characters")
    for arg in ("x" * 65, "scan\n2", "a\x00b"):
        out.append((C.CMD_START, {"argument": arg}, key))
    return out


def test_bad_fields_in_operator_commands_move_nothing_and_are_counted(rig):
    cases = bad_operator_commands()
    t = rig.truth
    rig.run(1.2)
    before = dict(zip(t.check.reasons, t.check.counts))
    st0 = rig.status
    t.reset()
    for code, fields, _ in cases:
        rig.send(code, **fields)
        rig.run(0.2)
    rig.run(3.0)
    print(f"{len(cases)} bad operator commands: peak |v| {t.peak_v:.4f} m/s, "
          f"|omega| {t.peak_w:.4f} rad/s over {t.n} ground-truth messages")
    assert t.n > 50
    assert t.peak_v < V_REST and t.peak_w < W_REST, (t.peak_v, t.peak_w)
    after = dict(zip(t.check.reasons, t.check.counts))
    expected = {}
    for *_, key in cases:
        expected[key] = expected.get(key, 0) + 1
    got = {k: after.get(k, 0) - before.get(k, 0) for k in set(after) | set(expected)}
    assert {k: n for k, n in got.items() if n} == expected
    assert t.check.receiver == "rmmt_daq" and t.check.rejected == sum(t.check.counts)
    st = rig.status
    assert st.cmds_rejected - st0.cmds_rejected == len(cases)
    assert st.cmds_accepted == st0.cmds_accepted
    assert st.tile_x == st0.tile_x and st.tile_y == st0.tile_y and st.heading_deg == st0.heading_deg
    # every one was validly signed: the verifier accepted it, the field check refused it
    assert rig.daq.verifier.counters["accepted"] >= st.cmds_accepted + len(cases)


def test_a_valid_nudge_still_moves(rig):
    t = rig.truth
    t.reset()
    rig.do(C.CMD_NUDGE_LEFT, nudge_deg=10.0, timeout=20)
    assert t.peak_w > 0.05
