"""Property tests: scenario files generated and mutated at random get a ScenarioError that names the
file and the field, or load as a scenario whose every number is finite and bounded: never a traceback."""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st

from zuav.scenario import MAX_MEMORY_BYTES, ScenarioError, memory_estimate_bytes, parse_scenario

VALID = {
    "name": "fuzz", "duration_s": 20.0, "seed": 1, "wind": [1.0, 0.0, 0.0], "turbulence": "light",
    "origin": {"lat_deg": 47.4, "lon_deg": 8.5, "alt_m": 400.0},
    "timing": {"physics_hz": 250, "autopilot_hz": 25, "log_hz": 10},
    "geofence": {"max_horizontal_m": 500.0, "max_altitude_m": 100.0},
    "vehicles": [{"id": 1, "start": [0.0, 0.0, 0.0], "yaw_deg": 10.0, "takeoff_time_s": 1.0,
                  "mission": [[5.0, 0.0, 10.0], [5.0, 5.0, 12.0]], "mission_end": "land"}],
    "emitters": [{"id": "j", "medium": "rf", "kind": "noise_jammer", "pos": [10.0, 0.0, 1.0], "eirp_dbm": 0.0}],
    "faults": [{"vehicle": 1, "sensor": "baro", "mode": "offset", "value": [10.0], "start_s": 2.0}],
}


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _tables(v) -> bool:
    """A list written as [[k]] tables: every entry a table (a mixed list, e.g. a mutated wind = [{}, 0, 0],
    stays an inline array)."""
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(doc: dict) -> str:
    lines = [f"{k} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and not _tables(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {toml_value(vv)}" for kk, vv in v.items()]
        elif _tables(v):
            for entry in v:
                lines.append(f"[[{k}]]")
                lines += [f"{kk} = {toml_value(vv)}" for kk, vv in entry.items()]
    return "\n".join(lines) + "\n"


def paths(node, prefix=()):
    """Every leaf and container path of the document."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from paths(v, (*prefix, i))


ALL_PATHS = list(paths(VALID))
HOSTILE = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e9, -1e9, 0.0, -1.0, 0, -1, 2**62,
                     "", "x" * 300, "../../etc", [], [1.0], [1.0, 2.0, 3.0, 4.0], True, {}]),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**63, 2**63 - 1), st.text(max_size=20),
)


def mutate(doc, path, value, delete):
    import copy

    doc = copy.deepcopy(doc)
    node = doc
    for p in path[:-1]:
        node = node[p]
    if delete:
        if isinstance(node, dict):
            node.pop(path[-1], None)
        elif isinstance(node, list) and len(node) > 0:
            node.pop(path[-1])
    else:
        node[path[-1]] = value
    return doc


def check(text: str):
    try:
        scn = parse_scenario(text, "fuzz.toml")
    except ScenarioError as e:
        msg = str(e)
        assert msg.startswith("fuzz.toml: "), msg
        assert len(msg.split(": ", 2)) >= 3, msg  # file: field: problem
        return None
    # accepted: every number finite, the run bounded
    for v in scn.vehicles:
        assert all(math.isfinite(x) for x in (*v.start, v.yaw_deg, v.takeoff_time_s))
        assert all(math.isfinite(x) for wp in v.mission for x in wp)
    assert math.isfinite(scn.duration_s) and all(math.isfinite(x) for x in scn.wind)
    assert -90 <= scn.origin.lat_deg <= 90 and memory_estimate_bytes(scn) <= MAX_MEMORY_BYTES
    return scn


def test_the_valid_document_is_valid():
    assert check(to_toml(VALID)) is not None


@settings(max_examples=400, deadline=None)
@given(path=st.sampled_from(ALL_PATHS), value=HOSTILE, delete=st.booleans())
@example(path=("wind", 0), value={}, delete=False)  # once broke this file's TOML writer, not the loader
def test_a_mutated_scenario_is_rejected_with_file_and_field_or_loads_bounded(path, value, delete):
    try:
        text = to_toml(mutate(VALID, path, value, delete))
    except TypeError:
        return
    check(text)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=300))
def test_arbitrary_text_never_raises_anything_but_scenario_error(text):
    check(text)


def test_the_reported_absurdities_of_issue_7_are_each_named():
    import re

    cases = {
        "duration_s": ("duration_s = 20.0", "duration_s = 1e9"),
        "origin.lat_deg": ("lat_deg = 47.4", "lat_deg = 1000.0"),
        "vehicles[0].takeoff_time_s": ("takeoff_time_s = 1.0", "takeoff_time_s = -3.0"),
        "vehicles[0].mission[0]": ("[[5.0, 0.0, 10.0]", "[[1e9, 0.0, 10.0]"),
        "wind[0]": ("wind = [1.0, 0.0, 0.0]", "wind = [nan, 0.0, 0.0]"),
        "vehicles[0].yaw_deg": ("yaw_deg = 10.0", "yaw_deg = inf"),
    }
    base = to_toml(VALID)
    for field, (old, new) in cases.items():
        assert old in base, old
        try:
            parse_scenario(base.replace(old, new, 1), "bad.toml")
        except ScenarioError as e:
            assert re.match(rf"bad\.toml: {re.escape(field)}: ", str(e)), (field, str(e))
        else:
            raise AssertionError(f"{new} was accepted")
