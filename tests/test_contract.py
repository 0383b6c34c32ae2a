"""The wire contract: schemas in sync with the code, validation on decode, keys, the compose file."""

import json
import shlex
from pathlib import Path

import msgspec
import pytest
import yaml

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.schemas import render
from zuav.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent


def test_schemas_directory_matches_the_message_types():
    expected = render()
    on_disk = {p.name: p.read_text() for p in (ROOT / "schemas").glob("*.json")}
    assert sorted(on_disk) == sorted(expected), "run `python -m zuav.bus.schemas` and commit schemas/"
    for name, text in expected.items():
        assert on_disk[name] == text, f"schemas/{name} is stale: run `python -m zuav.bus.schemas`"


def test_every_type_the_contract_names_has_a_schema():
    """A key's message type without a schema would be recorded without one (Foxglove could not read it)."""
    from zuav.bus.contract import ROWS

    named = {row.type for row in ROWS if row.type is not None}
    assert named <= set(m.BUS_TYPES) | set(m.FOXGLOVE_TYPES.values()), named - set(m.BUS_TYPES)


def test_schemas_are_self_contained_objects_as_foxglove_reads_them():
    for name, schema in codec.all_schemas().items():
        assert schema["type"] == "object" and "$ref" not in json.dumps(schema), name
        assert schema["title"] == name


def test_decode_validates_types_lengths_ranges_and_unknown_fields():
    good = m.Command(kind="goto", target_enu=[1.0, 2.0, 3.0])
    assert codec.decode(codec.encode(good), m.Command) == good
    for bad, why in [(b'{"kind": "flip"}', "kind"), (b'{"kind": "goto", "target_enu": [1, 2]}', "target_enu"),
                     (b'{"kind": "hold", "speed": 3}', "speed"), (b"not json", "JSON"),
                     (b'{"t": -1, "source": "a", "kind": "k"}', "t")]:
        cls = m.Event if b'"source"' in bad else m.Command
        with pytest.raises(codec.DecodeError, match=why):
            codec.decode(bad, cls)


def test_a_payload_is_checked_against_its_keys_type_and_encoding():
    key = keys.cmd("w", 3)
    payload = codec.encode(m.Command(kind="land"))
    assert codec.decode_for_key(key, payload, "application/json;zuav.Command").kind == "land"
    with pytest.raises(codec.DecodeError, match="encoding"):
        codec.decode_for_key(key, payload, "application/json;zuav.Event")
    assert codec.decode_for_key(keys.mavlink("w", 3, "up"), b"\xfd\x00", "zenoh/bytes") is None


def test_key_expressions_are_built_in_one_place_and_checked():
    assert keys.truth("demo", 2) == "zuav/demo/uav/2/truth"
    assert keys.sensor("demo", 2, "gnss") == "zuav/demo/uav/2/sensor/gnss"
    assert keys.step("demo", "uav", 2) == "zuav/demo/step/uav/2"
    assert keys.agent_of_alive("zuav/demo/alive/recorder/0") == "recorder/0"
    assert keys.with_world("zuav/a/uav/1/truth", "b") == "zuav/b/uav/1/truth"
    for bad in ("a/b", "", "x*"):
        with pytest.raises(ValueError):
            keys.truth(bad, 1)
    with pytest.raises(ValueError, match="sensor kind"):
        keys.sensor("w", 1, "sonar")


def test_stamps_round_trip_and_garbage_attachments_are_ignored():
    s = codec.unpack_stamp(codec.pack_stamp(41, 12.34, "uav/7"))
    assert (s.seq, s.t_ns, s.publisher) == (41, 12_340_000_000, "uav/7")
    assert codec.unpack_stamp(b"xx") is None and codec.unpack_stamp(None) is None


def test_every_compose_service_runs_a_valid_zuav_command():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"router", "clock", "recorder", "uav1", "uav2", "uav3", "uav4"} <= set(services)
    parser = build_parser()
    for name, svc in services.items():
        cmd = svc["command"]
        argv = cmd if isinstance(cmd, list) else shlex.split(cmd)
        args = parser.parse_args(argv)  # exits (SystemExit) on an invalid invocation
        assert args.func is not None, name
        if "scenario" in vars(args) and getattr(args, "scenario", None):
            assert (ROOT / args.scenario).is_file(), f"{name}: {args.scenario}"
    assert (ROOT / "deploy" / "Dockerfile").is_file()
    assert services["uav3"]["command"][:3] == ["uav", "--id", "3"]
