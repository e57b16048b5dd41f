"""QGroundControl .plan files: reading, writing, geofence, refusals."""

import copy
import json
import math

import numpy as np
import pytest

from companion.mission.files import (
    MissionFormat,
    load_mission,
    mission_to_local,
    save_plan,
)
from companion.mission.geodesy import LocalFrame
from companion.mission.items import CORRIDOR_SCRIPT_ID, MissionError

HOME = [37.0, -122.0, 12.5]
FRAME = LocalFrame(*HOME)
# local (east, north) of the waypoints, m
LOCAL = [(0.0, 0.0), (60.0, 0.0), (60.0, 45.0), (-10.0, 70.0)]
GEOFENCE = {
    "circles": [{"circle": {"center": [37.0002, -121.9995], "radius": 150}, "inclusion": True}],
    "polygons": [],
    "version": 2,
}


def waypoint(e, n, jump_id):
    lat, lon, _ = FRAME.to_geodetic(e, n)
    return {
        # keys QGroundControl 4.x writes for a simple waypoint
        "AMSLAltAboveTerrain": None,
        "Altitude": 0,
        "AltitudeMode": 1,
        "autoContinue": True,
        "command": 16,
        "doJumpId": jump_id,
        "frame": 3,
        "params": [0, 0, 0, None, float(lat), float(lon), 0],
        "type": "SimpleItem",
    }


def corridor(width_m, limit_m_s, jump_id):
    return {
        "autoContinue": True,
        "command": 217,
        "doJumpId": jump_id,
        "frame": 2,
        "params": [CORRIDOR_SCRIPT_ID, width_m, limit_m_s, 0, 0, 0, 0],
        "type": "SimpleItem",
    }


def qgc_plan():
    """A plan as QGroundControl saves it (yaw null = NaN, extra keys)."""
    items = [
        corridor(18.0, 0.0, 1),
        waypoint(*LOCAL[1], 2),
        corridor(11.0, 2.5, 3),
        waypoint(*LOCAL[2], 4),
        waypoint(*LOCAL[3], 5),
    ]
    return {
        "fileType": "Plan",
        "geoFence": GEOFENCE,
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 3,
            "firmwareType": 3,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": HOME,
            "vehicleType": 10,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def fields(item):
    """An item's fields, NaN replaced by a marker so that NaN equals NaN."""
    return [("NaN" if isinstance(v, float) and math.isnan(v) else v) for v in vars(item).values()]


def write(tmp_path, doc, name="plan.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc, indent=4))
    return path


def test_parse_qgc_plan(tmp_path):
    mf = load_mission(write(tmp_path, qgc_plan()), default_width_m=5.0)
    assert mf.format is MissionFormat.PLAN
    home = mf.items[0]
    assert (home.seq, home.command, home.frame) == (0, 16, 0)
    assert (home.x_lat_deg, home.y_lon_deg, home.z_alt_m) == tuple(HOME)
    assert [it.seq for it in mf.items] == list(range(6))
    assert mf.items[2].command == 16 and math.isnan(mf.items[2].param4)  # null -> NaN
    assert mf.geofence == GEOFENCE
    assert mf.origin == FRAME
    local = mission_to_local(mf)
    np.testing.assert_allclose(local.waypoints_m, LOCAL, atol=0.01)
    assert local.widths_m.tolist() == [18.0, 11.0, 11.0]
    assert local.speed_limits_m_s.tolist() == [0.0, 2.5, 2.5]


def test_plan_round_trip_keeps_items_and_geofence(tmp_path):
    first = load_mission(write(tmp_path, qgc_plan()), default_width_m=5.0)
    out = save_plan(first.items, tmp_path / "out.plan", geofence=first.geofence)
    doc = json.loads(out.read_text())  # strict JSON: NaN written as null
    assert doc["fileType"] == "Plan" and doc["mission"]["plannedHomePosition"] == HOME
    assert doc["mission"]["items"][1]["params"][3] is None
    assert [it["doJumpId"] for it in doc["mission"]["items"]] == [1, 2, 3, 4, 5]
    for key in ("geoFence", "rallyPoints", "mission", "version", "groundStation"):
        assert key in doc  # QGroundControl's loader needs all of these
    assert "firmwareType" in doc["mission"]
    second = load_mission(out, default_width_m=5.0)
    assert second.geofence == GEOFENCE
    assert [fields(it) for it in second.items] == [fields(it) for it in first.items]
    again = save_plan(second.items, tmp_path / "again.plan", geofence=second.geofence)
    assert again.read_text() == out.read_text()


def test_save_plan_home_argument_and_default_fence(tmp_path):
    mf = load_mission(write(tmp_path, qgc_plan()), default_width_m=5.0)
    out = save_plan(mf.items, tmp_path / "h.plan", home=LocalFrame(37.0001, -122.0001, 3.0))
    doc = json.loads(out.read_text())
    assert doc["mission"]["plannedHomePosition"] == [37.0001, -122.0001, 3.0]
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    out = save_plan(mf.items, tmp_path / "t.plan", home=(37.0002, -122.0, 0.0))
    assert load_mission(out, default_width_m=5.0).origin == LocalFrame(37.0002, -122.0, 0.0)


def test_do_jump_target_is_translated_from_do_jump_id(tmp_path):
    doc = qgc_plan()
    items = doc["mission"]["items"]
    for k, it in enumerate(items):
        it["doJumpId"] = 100 + k  # ids need not be seqs
    items.append(
        {
            "autoContinue": True,
            "command": 177,
            "doJumpId": 200,
            "frame": 2,
            "params": [103, 2, 0, 0, 0, 0, 0],  # jump to the item with doJumpId 103
            "type": "SimpleItem",
        }
    )
    mf = load_mission(write(tmp_path, doc), default_width_m=5.0)
    assert mf.items[-1].command == 177
    assert mf.items[-1].param1 == 4.0  # items[3] is seq 4 (home is seq 0)
    items[-1]["params"][0] = 42
    with pytest.raises(MissionError, match=r"mission.items\[5\]: DO_JUMP to doJumpId 42"):
        load_mission(write(tmp_path, doc), default_width_m=5.0)


def test_plan_without_geofence_loads(tmp_path):
    doc = qgc_plan()
    del doc["geoFence"]
    assert load_mission(write(tmp_path, doc), default_width_m=5.0).geofence is None


def mutate(fn):
    doc = qgc_plan()
    fn(doc)
    return doc


def _set(path, value):
    def apply(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return apply


def _items(doc):
    return doc["mission"]["items"]


SURVEY = {
    "type": "ComplexItem",
    "complexItemType": "survey",
    "version": 5,
    "polygon": [[37.0, -122.0], [37.001, -122.0], [37.001, -121.999]],
}


@pytest.mark.parametrize(
    ("fn", "words"),
    [
        (_set(["fileType"], "GeoFence"), ['fileType must be "Plan"']),
        (lambda d: d.pop("mission"), ["mission: missing"]),
        (
            lambda d: d["mission"].pop("plannedHomePosition"),
            ["mission.plannedHomePosition", "[latitude, longitude, altitude]"],
        ),
        (
            _set(["mission", "plannedHomePosition"], [95.0, -122.0, 0]),
            ["mission.plannedHomePosition", "[0] (latitude) 95.0 out of range -90..90"],
        ),
        (
            _set(["mission", "plannedHomePosition"], [None, -122.0, 0]),
            ["mission.plannedHomePosition", "latitude) nan is not a number"],
        ),
        (
            lambda d: _items(d)[3]["params"].__setitem__(4, None),
            ["mission.items[3]: command 16 needs params[4..6] (lat, lon, alt)"],
        ),
        (
            lambda d: _items(d)[3]["params"].__setitem__(5, 200.0),
            ["mission.items[3]: params[5] (longitude) 200.0 out of range -180..180"],
        ),
        (
            lambda d: _items(d).insert(1, SURVEY),
            ["mission.items[1]: ComplexItem 'survey' is not supported"],
        ),
        (lambda d: _items(d)[0].__setitem__("type", "Foo"), ["mission.items[0]: type must be"]),
        (lambda d: _items(d)[1].pop("command"), ["mission.items[1]: command missing"]),
        (
            lambda d: _items(d)[1].__setitem__("command", "16"),
            ["mission.items[1]: command must be a number, got str"],
        ),
        (
            lambda d: _items(d)[1].__setitem__("command", 16.5),
            ["mission.items[1]: command must be an integer"],
        ),
        (
            lambda d: _items(d)[1].__setitem__("params", [0, 0, 0, 0, 37.0, -122.0]),
            ["mission.items[1]: params must be a list of 7 numbers"],
        ),
        (
            lambda d: _items(d)[1]["params"].__setitem__(0, "a"),
            ["mission.items[1]: params[0] must be a number, got str"],
        ),
        (
            lambda d: _items(d)[1].__setitem__("autoContinue", "yes"),
            ["mission.items[1]: autoContinue must be true or false"],
        ),
        (
            lambda d: _items(d)[0]["params"].__setitem__(1, -3.0),
            ["mission.items[0]: params[1] (corridor width) must be > 0 m"],
        ),
        (
            lambda d: _items(d)[1].__setitem__("frame", 1),
            ["mission.items[1]: frame 1 (MAV_FRAME_LOCAL_NED) is not a global"],
        ),
        (_set(["mission", "items"], {}), ["mission.items: missing or not a list"]),
        (_set(["geoFence"], [1, 2]), ["geoFence: must be an object"]),
    ],
)
def test_malformed_plan_names_item_and_field(tmp_path, fn, words):
    doc = copy.deepcopy(qgc_plan())
    fn(doc)
    with pytest.raises(MissionError) as err:
        load_mission(write(tmp_path, doc), default_width_m=5.0)
    message = str(err.value)
    assert message.startswith(str(tmp_path / "plan.json")), message
    for w in words:
        assert w in message, message


def test_invalid_json_names_line_and_column(tmp_path):
    path = tmp_path / "broken.plan"
    path.write_text('{\n  "fileType": "Plan",\n  "mission": {,\n}')
    with pytest.raises(MissionError, match=r"broken.plan: not valid JSON: .*line 3 column 15"):
        load_mission(path, default_width_m=5.0)
    path.write_text("[1, 2]")
    with pytest.raises(MissionError, match="broken.plan: a .plan is a JSON object"):
        load_mission(path, default_width_m=5.0)


def test_json_content_is_a_plan_whatever_the_extension(tmp_path):
    path = write(tmp_path, qgc_plan(), name="mission.txt")
    assert load_mission(path, default_width_m=5.0).format is MissionFormat.PLAN
