"""The channel registry against lcmtypes/*.lcm: types exist, names fit, messages
follow the conventions (utime first, a seq, units in field names)."""
import re
from pathlib import Path

import pytest

import lcmtypes
from mrobot_common import channels

LCM_DIR = Path(lcmtypes.__file__).parent
EMBEDDED = {"auth_t"}          # structs carried inside messages, never on a channel
FIELD_RE = re.compile(r"^\s*(?!const)([a-z_0-9]+)\s+([a-zA-Z_0-9]+)(\[[^\]]*\])?\s*;", re.M)
UNIT_SUFFIXES = ("_m", "_mm", "_rad", "_deg", "_mps", "_mmps", "_radps", "_degps", "_mps2",
                 "_mmps2", "_radps2", "_degps2", "_s", "_ms", "_v", "_dv", "_px", "_c", "_hz")
DIMENSIONLESS = {"rotation", "axis", "covariance"}   # documented in the .lcm comments


def parse(path: Path):
    text = re.sub(r"//[^\n]*", "", path.read_text())
    pkg = re.search(r"^\s*package\s+(\w+)\s*;", text, re.M)
    structs = re.findall(r"\bstruct\s+(\w+)", text)
    body = text[text.index("{") + 1:text.rindex("}")]
    fields = FIELD_RE.findall(body)
    return (pkg.group(1) if pkg else None), structs, fields


@pytest.mark.parametrize("path", sorted(LCM_DIR.glob("*.lcm")), ids=lambda p: p.stem)
def test_one_struct_per_file_in_one_package(path):
    pkg, structs, _ = parse(path)
    assert pkg == lcmtypes.PACKAGE
    assert structs == [path.stem]


@pytest.mark.parametrize("path", sorted(p for p in LCM_DIR.glob("*.lcm") if p.stem not in EMBEDDED),
                         ids=lambda p: p.stem)
def test_message_conventions(path):
    _, _, fields = parse(path)
    assert fields[0][:2] == ("int64_t", "utime"), f"{path.name}: first field must be int64_t utime"
    names = [f[1] for f in fields]
    assert "seq" in names, f"{path.name}: needs a sequence number"
    for ftype, fname, _ in fields:
        if ftype in ("double", "float"):
            assert fname.endswith(UNIT_SUFFIXES) or fname in DIMENSIONLESS, \
                f"{path.name}: {ftype} {fname} has no unit in its name"


def test_every_command_carries_auth():
    for name in ("motion_cmd_t", "calibration_write_t", "operator_cmd_t", "motor_enable_t"):
        msg = lcmtypes.by_name(name)()
        assert isinstance(msg.auth, lcmtypes.auth_t)
        assert len(msg.auth.mac) == 32


def test_registry_types_exist_and_all_messages_have_a_channel():
    used = {c.type_name for c in channels.all_channels()}
    defined = set(lcmtypes.type_names()) - EMBEDDED
    assert used <= set(lcmtypes.type_names()), used - set(lcmtypes.type_names())
    assert defined <= used, f"message types with no channel: {defined - used}"
    for c in channels.all_channels():
        assert c.type is lcmtypes.by_name(c.type_name)
        assert c.rate_hz >= 0


def test_one_type_per_channel_and_name_limits():
    seen = set()
    for c in channels.all_channels():
        assert c.pattern not in seen
        seen.add(c.pattern)
        longest = c.name(channels.MAX_ROBOT_ID) if c.per_robot else c.name()
        assert channels.valid_name(longest), longest
        assert len(longest) <= channels.MAX_CHANNEL_LEN


def test_names_and_lookup_round_trip():
    assert channels.channel("STATE", 3) == "R3_STATE"
    assert channels.channel("SIM_GROUND_TRUTH") == "SIM_GROUND_TRUTH"
    for c in channels.all_channels():
        name = c.name(42) if c.per_robot else c.name()
        entry, rid = channels.lookup(name)
        assert entry is c and rid == (42 if c.per_robot else None)
        assert re.match(c.regex(), name)
    assert channels.lookup("R3_NOPE") is None
    assert channels.lookup("FOREIGN") is None


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", channels.MAX_ROBOT_ID + 1])
def test_bad_robot_ids_rejected(bad):
    with pytest.raises(ValueError, match="robot id"):
        channels.channel("STATE", bad)


def test_valid_name_rejects_long_and_lowercase():
    assert not channels.valid_name("r3_state")
    assert not channels.valid_name("A" * 64)
    assert channels.valid_name("A" * 63)


def test_bindings_regenerate_when_stale(tmp_path):
    out = lcmtypes.generate(tmp_path)
    assert (out / "robot_state_t.py").exists()
    assert not lcmtypes.is_stale(tmp_path)
    (out / "robot_state_t.py").unlink()
    assert lcmtypes.is_stale(tmp_path)
