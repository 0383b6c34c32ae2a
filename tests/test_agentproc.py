"""Agent descriptions become processes in one place, and every agent kind has its own entry point."""

import subprocess
import sys

import pytest

from zuav.runtime.agentproc import AGENT_KINDS, AgentSpec, parser_for
from zuav.runtime.distributed import world_agents
from zuav.scenario import parse_scenario


def test_an_agent_spec_becomes_the_arguments_its_entry_point_parses():
    spec = AgentSpec("uav", "3", "w", ("tcp/127.0.0.1:1234",), {"scenario": "s.toml", "ideal": True, "seed": None})
    argv = spec.argv()
    assert argv == ["--id", "3", "--world", "w", "--scenario", "s.toml", "--ideal", "--connect", "tcp/127.0.0.1:1234"]
    args = parser_for("uav").parse_args(argv)
    assert (args.id, args.world, args.scenario, args.ideal, args.seed) == (3, "w", "s.toml", True, None)
    assert spec.command()[1:4] == ["-P", "-m", "zuav.agents.uav"] and spec.name == "uav/3"
    clock = AgentSpec("clock", "0", "w", (), {"expect": ["recorder/0", "emitter/j"], "step_timeout": 2.5})
    args = parser_for("clock").parse_args(clock.argv())
    assert args.expect == ["recorder/0", "emitter/j"] and args.step_timeout == 2.5
    router = AgentSpec("router", "0", "w", ("tcp/127.0.0.1:9",))
    assert router.argv() == ["--listen", "tcp/127.0.0.1:9"]


def test_a_description_the_entry_point_would_refuse_is_refused_here():
    with pytest.raises(ValueError, match="unknown agent kind"):
        AgentSpec("jammer2000", "1", "w").argv()
    with pytest.raises(ValueError, match="refuses"):
        AgentSpec("uav", "1", "w", (), {"no_such_option": 1}).argv()
    with pytest.raises(ValueError, match="refuses"):
        AgentSpec("uav", "not-a-number", "w").argv()


def test_a_worlds_agents_come_from_its_scenario_clock_last():
    scn = parse_scenario('name = "w"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
                         '[[vehicles]]\nid = 2\nstart = [5.0, 0.0, 0.0]\n'
                         '[[emitters]]\nid = "j"\nmedium = "rf"\nkind = "noise_jammer"\npos = [0.0, 0.0, 1.0]\n')
    specs = world_agents(scn, "w.toml", "tcp/127.0.0.1:5", mcap_path="run.mcap")
    assert [s.name for s in specs] == ["router/0", "recorder/0", "uav/1", "uav/2", "emitter/j", "clock/0"]
    for s in specs:
        s.argv()  # each is a valid invocation of its entry point


@pytest.mark.parametrize("kind", sorted(AGENT_KINDS))
def test_every_agent_kind_has_its_own_entry_point(kind):
    module = AGENT_KINDS[kind].module
    res = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith(f"usage: zuav {kind}"), res.stderr


def test_an_entry_point_reports_a_bad_scenario_with_a_message_not_a_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_s = nan\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n')
    res = subprocess.run([sys.executable, "-m", "zuav.agents.uav", "--id", "1", "--scenario", str(bad)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "bad.toml: duration_s: must be a finite number" in res.stderr
    assert "Traceback" not in res.stderr
