"""Variants flown side by side in one vehicle stack give, number for number, what each gives alone in
run_batch (zuav.runtime.stacked): seeds per vehicle, each variant's attackers on its own vehicles only,
a variant under attack next to one that is not yet."""

import msgspec
import pytest

from zuav.models.effects import Effects
from zuav.runtime.batch import run_batch
from zuav.runtime.stacked import run_stacked, stack_key
from zuav.scenario import scenario_from_dict

BASE = {
    "name": "stk", "duration_s": 12.0, "seed": 1,
    "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 0.5,
                  "mission": [[0.0, 10.0, 8.0], [10.0, 10.0, 8.0]], "mission_end": "hold"}],
    "attackers": [{"id": "dragger", "kind": "gnss-spoof", "pos": [-40.0, 0.0, 2.0], "eirp_dbm": -57.0,
                   "strategy": "ramp", "offset_enu": [40.0, 0.0, 0.0], "accel_m_s2": 0.5, "speed_m_s": 3.0,
                   "multi": "per-victim", "activation": {"windows": [[5.0, 1e6]]}},
                  {"id": "jam", "kind": "jammer", "pos": [20.0, 0.0, 2.0], "eirp_dbm": -40.0,
                   "activation": {"windows": [[3.0, 1e6]]}}],
}


def variant(seed: int, accel: float, start_s: float, jam_dbm: float, *, second: bool = False):
    d = msgspec.json.decode(msgspec.json.encode(BASE))
    d["seed"] = seed
    d["attackers"][0]["accel_m_s2"] = accel
    d["attackers"][0]["activation"]["windows"] = [[start_s, 1e6]]
    d["attackers"][1]["eirp_dbm"] = jam_dbm
    if second:  # a two-vehicle variant: ids repeat across variants in the stack
        d["vehicles"].append(dict(d["vehicles"][0], id=2, start=[5.0, 0.0, 0.0]))
    return scenario_from_dict(d, f"variant seed {seed}")


def test_variants_in_one_stack_give_what_each_gives_alone():
    scns = [variant(1, 0.5, 5.0, -40.0), variant(2, 0.5, 5.0, -40.0), variant(1, 2.0, 9.0, -20.0),
            variant(3, 0.1, 5.0, -80.0, second=True), variant(4, 0.5, 30.0, -40.0)]
    assert len({stack_key(s) for s in scns}) == 1
    stacked = run_stacked(scns)
    alone = [run_batch(s, None, quiet=True, record=False) for s in scns]
    for s, a, b in zip(scns, stacked, alone):
        assert a["vehicles"] == b["vehicles"], f"seed {s.seed}"
        assert a["events"] == b["events"] and a["seed"] == s.seed
    # the variants did differ (the comparison is not of five equal flights): the stronger, later drag
    # moved its vehicle more, and the variant whose spoofer never came on was not spoofed
    dev = [a["vehicles"][0]["max_deviation_m"] for a in stacked]
    assert dev[2] != dev[0] and dev[0] != dev[1]
    assert not any(r["attacker"] == "dragger" for r in stacked[4]["vehicles"][0]["attacks"])
    assert any(r["attacker"] == "dragger" for r in stacked[0]["vehicles"][0]["attacks"])


def test_scenarios_that_differ_in_what_the_stack_holds_once_do_not_share_it():
    a, b = variant(1, 0.5, 5.0, -40.0), variant(1, 0.5, 5.0, -40.0)
    b = msgspec.structs.replace(b, wind=[3.0, 0.0, 0.0])
    assert stack_key(a) != stack_key(b)
    with pytest.raises(ValueError, match="cannot share a stack"):
        run_stacked([a, b])


def test_effects_concat_is_the_inverse_of_rows():
    a, b = Effects.none(2), Effects.none(3)
    a.gnss_jam_power_dbm[1] = -70.0
    b.set_fault("baro", 2, "offset", 5.0)
    b.sources.append(("jam", "jammer", [True, False, True]))
    both = Effects.concat([a, b])
    assert both.n == 5 and both.gnss_jam_power_dbm[1] == -70.0
    assert both.fault("baro").mode[4] != 0 and both.fault("baro").mode[:4].tolist() == [0, 0, 0, 0]
    assert both.sources[0][2].tolist() == [False, False, True, False, True]
    back = both.rows([2, 3, 4])
    assert back.fault("baro").value[2, 0] == 5.0 and back.sources[0][2].tolist() == [True, False, True]
