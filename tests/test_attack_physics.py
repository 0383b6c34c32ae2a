"""Attack physics against the receiver models (issue #19): what a recording draws is what the model does."""

import numpy as np
import pytest

from zuav.models.propagation import Emission, effect_radius_m, effects_at
from zuav.runtime.stack import VehicleStack
from zuav.scenario import parse_scenario


def _fixes(emission: Emission, distances: list[float]) -> np.ndarray:
    """(D,) a 3-D fix at each distance from the jammer, for receivers that were tracking every satellite
    (the scenario's default receiver, as a vehicle carries it)."""
    text = "name = 'rx'\nduration_s = 1.0\n" + "".join(
        f"[[vehicles]]\nid = {i + 1}\nstart = [{d}, 0.0, 0.0]\n" for i, d in enumerate(distances))
    st = VehicleStack(parse_scenario(text, "rx.toml"))
    eff = effects_at([emission], st.state[:, 0:3], None, st.ids)
    return st.gnss.measure(st.truth(), eff).fix_type == 3


@pytest.mark.parametrize("waveform", ["cw", "matched", "broadband"])
@pytest.mark.parametrize("eirp_dbm", [10.0, 30.0])
def test_the_jammers_drawn_radius_is_where_the_receiver_loses_its_fix(waveform, eirp_dbm):
    """A recording's sphere around a jammer (effect_radius_m) is the receiver's own fix-loss distance: 1 %
    inside it there is no 3-D fix, 1 % outside there is (it was 28 % larger, from a textbook J/S, for the
    10 mW broadband jammer: 2.26 km drawn, 1.63 km where the fix went)."""
    from zuav.models.propagation import WAVEFORM_Q

    e = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=eirp_dbm, waveform_q=WAVEFORM_Q[waveform])
    r = effect_radius_m(e)
    inside, outside = _fixes(e, [0.99 * r, 1.01 * r])
    assert not inside and outside, (waveform, eirp_dbm, r)
    if eirp_dbm == 10.0 and waveform == "broadband":
        assert r == pytest.approx(1628.0, abs=1.0)
