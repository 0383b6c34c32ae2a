"""How far sound reaches a gyro: ISO 9613-1 absorption, and scenarios/acoustic-range.toml against the range
reported for Son et al.'s attack (issue #19)."""

from pathlib import Path

import numpy as np
import pytest

from zuav.models.propagation import Atmosphere, Emission, effect_radius_m, sound_absorption_db_m, sound_reach_m, spl_at
from zuav.runtime.batch import run_batch
from zuav.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "acoustic-range.toml"
# ISO 9613-2:1996 Table 2, atmospheric attenuation [dB/km] at the octave bands' exact mid-band frequencies
# (1000 * 10^(3k/10) Hz: 63.1 ... 7943 Hz), computed there from ISO 9613-1
BANDS_HZ = [1000.0 * 10.0 ** (3 * k / 10) for k in range(-4, 4)]
ISO9613_2_TABLE_2 = {
    (10.0, 70.0): [0.1, 0.4, 1.0, 1.9, 3.7, 9.7, 32.8, 117.0],
    (20.0, 70.0): [0.1, 0.3, 1.1, 2.8, 5.0, 9.0, 22.9, 76.6],
    (30.0, 70.0): [0.1, 0.3, 1.0, 3.1, 7.4, 12.7, 23.1, 59.3],
    (15.0, 20.0): [0.3, 0.6, 1.2, 2.7, 8.2, 28.2, 88.8, 202.0],
    (15.0, 50.0): [0.1, 0.5, 1.2, 2.2, 4.2, 10.8, 36.2, 129.0],
    (15.0, 80.0): [0.1, 0.3, 1.1, 2.4, 4.1, 8.3, 23.7, 82.8],
}


@pytest.mark.parametrize("air", sorted(ISO9613_2_TABLE_2))
def test_absorption_is_iso_9613_1(air):
    t, rh = air
    got = [1000.0 * float(sound_absorption_db_m(f, Atmosphere(t, rh))) for f in BANDS_HZ]
    for g, want in zip(got, ISO9613_2_TABLE_2[air]):
        assert g == pytest.approx(want, abs=0.051 + 0.005 * want), (air, got)  # the table's rounding, 0.5 %


def test_at_a_gyros_resonance_the_air_takes_most_of_a_dB_per_metre_and_cold_air_less():
    a = Atmosphere()
    assert float(sound_absorption_db_m(27e3, a)) == pytest.approx(0.81, abs=0.01)
    assert float(sound_absorption_db_m(27e3, Atmosphere(0.0, 50.0))) < 0.4 * float(sound_absorption_db_m(27e3, a))
    # the level falls by spreading and absorption; the distance where it reaches a level is where it does
    e = Emission("s", "acoustic", "tone", (0.0, 0.0, 0.0), spl_1m_db=140.0, freq_hz=27e3)
    for atm in (a, Atmosphere(sound_absorption=False), Atmosphere(-10.0, 90.0)):
        r = sound_reach_m(140.0, 27e3, 108.0, atm)
        assert float(spl_at(e, np.array([[r, 0.0, 0.0]]), atm)[0]) == pytest.approx(108.0, abs=1e-6)
    assert sound_reach_m(140.0, 27e3, 108.0, Atmosphere(sound_absorption=False)) == pytest.approx(39.8, abs=0.1)
    assert sound_reach_m(140.0, 27e3, 108.0, a) == pytest.approx(13.0, abs=0.1)
    # the sphere a recording draws (REACH_SPL_DB = 100 dB) is the absorbed one in the scenario's air
    assert effect_radius_m(e, a) == pytest.approx(sound_reach_m(140.0, 27e3, 100.0, a))
    assert effect_radius_m(e, Atmosphere(sound_absorption=False)) == pytest.approx(100.0)


def _outcomes(absorption: bool, seed: int) -> dict[int, bool]:
    scn = load_scenario(SCENARIO)
    scn.atmosphere.sound_absorption = absorption
    scn.seed = seed
    res = run_batch(scn, None, quiet=True, record=False)
    dist = {v.id: d for v, d in zip(scn.vehicles, (5, 10, 20, 40, 80))}
    return {dist[v["id"]]: bool(v["crashed"] or v["failsafe"]) for v in res["vehicles"]}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_140_dB_source_downs_a_drone_to_about_12_m_in_air_and_to_40_m_with_spreading_alone(seed):
    """At the gyro's resonance (27 kHz, z axis) a 140 dB source downs the drone as far as the level at the
    gyro stays above ~108 dB: with ISO 9613-1's absorption (0.81 dB/m) that is 12-14 m, with spreading
    alone 40 m, the range reported for Son et al.'s attack (seeds 1-5 in docs/architecture.md; the
    distances here keep clear of the thresholds)."""
    air = _outcomes(True, seed)
    assert air == {5: True, 10: True, 20: False, 40: False, 80: False}, air
    free = _outcomes(False, seed)
    assert free[5] and free[10] and free[20] and not free[80], free


@pytest.mark.parametrize("field, value, says", [
    ("temperature_c", -30.0, "[-20, 50]"), ("humidity_pct", 120.0, "[0, 100]"), ("pressure_kpa", 20.0, "[50, 110]"),
])
def test_air_outside_the_standards_range_is_refused(field, value, says):
    text = ("name = 'a'\nduration_s = 5.0\n[atmosphere]\n" + f"{field} = {value}\n"
            "[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n")
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "a.toml")
    assert f"atmosphere.{field}" in str(e.value) and says in str(e.value)
