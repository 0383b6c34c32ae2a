"""Issue #16, files and values: what used to be accepted and then fatal is refused at the door with the
field it concerns, and the tools that read files (replay, the Remote ID codec) refuse what is not theirs."""

import json
import signal
import subprocess
import sys
import time

import pytest

from zuav.bus import codec
from zuav.bus import messages as m
from zuav.remoteid.codec import RidError, decode, encode
from zuav.scenario import ScenarioError, parse_scenario

BASE = 'name = "v"\nduration_s = 10\n[[vehicles]]\nid = 1\nstart = [0, 0, 0]\n'


def refused(text: str, field: str, where: str = "<string>") -> str:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, where)
    assert field in str(e.value), str(e.value)
    return str(e.value)


@pytest.mark.parametrize("mode, value", [("offset", "1e300"), ("noise", "-1e300"), ("offset", "2e6")])
def test_a_fault_value_beyond_any_sensor_is_refused(mode, value):
    refused(BASE + f'[[faults]]\nvehicle = 1\nsensor = "baro"\nmode = "{mode}"\nvalue = [{value}]\n'
                   "start_s = 1.0\nstop_s = 2.0\n", "faults[0].value")


def test_a_missing_or_short_signing_key_file_is_refused_at_load(tmp_path):
    mav = '[mavlink]\nenabled = true\nsigning = "strict"\nkey_file = "{f}"\n'
    refused(BASE + mav.format(f="nope.key"), "mavlink.key_file", str(tmp_path / "s.toml"))
    (tmp_path / "short.key").write_text("abcd")
    refused(BASE + mav.format(f="short.key"), "mavlink.key_file", str(tmp_path / "s.toml"))
    (tmp_path / "good.key").write_text("11" * 32)
    parse_scenario(BASE + mav.format(f="good.key"), str(tmp_path / "s.toml"))  # beside the scenario


@pytest.mark.parametrize("host", ["999.999.999.999", "example.org", "1.2.3"])
def test_a_host_that_is_no_ipv4_address_is_named_as_such(host):
    msg = refused(BASE + f'[mavlink]\nenabled = true\nhost = "{host}"\n', "mavlink.host")
    assert "not an IPv4 address" in msg


@pytest.mark.parametrize("attacker", [
    'pos = [1e300, 0, 0]',
    'pos = [0, 0, 0]\n[attackers.activation]\nregion = { polygon = [[0, 0], [1e300, 0], [0, 10]] }',
    'pos = [0, 0, 0]\n[attackers.activation]\nregion = { center = [1e300, 0], radius_m = 10 }',
])
def test_attacker_coordinates_beyond_the_world_are_refused(attacker):
    refused(BASE + f'[[attackers]]\nid = "j"\nkind = "jammer"\n{attacker}\n', "attackers[0]")


def test_a_negative_seed_is_refused_in_the_file_and_on_the_command_line(tmp_path):
    refused("seed = -1\n" + BASE, "seed")
    scn = tmp_path / "s.toml"
    scn.write_text(BASE)
    res = subprocess.run([sys.executable, "-m", "zuav.cli", "run", str(scn), "--batch", "--seed", "-3", "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--seed" in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_summary_json_is_strict_json_even_for_a_vehicle_that_blew_up():
    from zuav.runtime.metrics import summary_text

    text = summary_text({"vehicles": [{"max_deviation_m": float("nan"), "path_length_m": float("inf"), "ok": 1.5}]})
    assert json.loads(text)["vehicles"][0] == {"max_deviation_m": None, "path_length_m": None, "ok": 1.5}
    assert "NaN" not in text and "Infinity" not in text


# -- replay ----------------------------------------------------------------------------------------
def _recording(path, channels):
    """An MCAP with one message per (key, log_time) in channels, as the recorder writes them."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("zuav.Event", "jsonschema", json.dumps(codec.json_schema(m.Event)).encode())
        ids = {}
        for key, t in channels:
            if key not in ids:
                ids[key] = w.register_channel(key, "json", sid, {"zenoh_key": key, "publisher": "x",
                                                                 "zenoh_encoding": codec.encoding_of(m.Event)})
            ev = m.Event(t=t / 1e9, source="x", kind="k", detail="")
            w.add_message(ids[key], log_time=t, data=codec.encode(ev), publish_time=t)
        w.finish()


def test_replay_refuses_channels_whose_keys_are_not_bus_keys(procs, tmp_path):
    _, ep = procs.router()
    path = tmp_path / "bad.mcap"
    _recording(path, [("", 0), ("zuav/w//event/x", 1), ("zuav/w/event/**", 2), ("zuav/w/event/x", 3)])
    p = procs.start("replay", "replay", str(path), "--connect", ep)
    assert p.wait(60) == 0, p.output
    assert "Traceback" not in p.output and "replayed 1 messages" in p.output, p.output
    assert p.output.count("not replaying channel") == 3


def test_replay_of_a_recording_with_a_huge_gap_stops_at_once_when_told(procs, tmp_path):
    """A 1e18 ns gap used to hang the replay, and it still published after SIGTERM."""
    _, ep = procs.router()
    path = tmp_path / "gap.mcap"
    _recording(path, [("zuav/w/event/x", 0), ("zuav/w/event/x", 10 ** 18)])
    p = procs.start("replay", "replay", str(path), "--connect", ep)
    assert p.wait_for_line("is shortened to", 30), p.output
    t0 = time.monotonic()
    p.signal(signal.SIGTERM)
    assert p.wait(20) == 0
    assert time.monotonic() - t0 < 9.0  # not the shortened gap's 10 s
    assert "replayed 1 messages" in p.output, p.output


# -- Remote ID -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("id_type, uasid", [(3, "00112233445566778899aabbccddeeff"), (4, "01" + "5a" * 19)])
def test_binary_uas_ids_of_the_utm_and_session_id_types_round_trip(id_type, uasid):
    """IDType 3 (UTM UUID) and 4 (Specific Session ID) are binary (F3411-22a); they used to be refused
    both ways ("UASID: not printable ASCII"), so an observer dropped real session-ID broadcasts."""
    frame = encode({"MessageType": 0, "IDType": id_type, "UAType": 2, "UASID": uasid})
    assert len(frame) == 25 and frame[2:2 + len(uasid) // 2] == bytes.fromhex(uasid)
    d = decode(frame)
    assert d["IDType"] == id_type and d["UASID"] == uasid and encode(d) == frame


def test_the_decoder_refuses_an_authentication_page_index_the_encoder_refuses():
    ok = encode({"MessageType": 2, "AuthType": 1, "DataPage": 0, "LastPageIndex": 15, "Length": 40,
                 "Timestamp": 1, "AuthData": "00"})
    assert decode(ok)["LastPageIndex"] == 15
    bad = bytearray(ok)
    bad[2] = 129
    with pytest.raises(RidError, match="LastPageIndex"):
        decode(bytes(bad))
    with pytest.raises(RidError, match="LastPageIndex"):
        encode({"MessageType": 2, "AuthType": 1, "DataPage": 0, "LastPageIndex": 129, "Length": 40,
                "Timestamp": 1, "AuthData": "00"})
