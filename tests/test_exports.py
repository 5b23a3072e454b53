"""Encodings and exports as the autopilots and ground stations read them (issue 14):
PX4 holds on the waypoint (not NAV_DELAY), NaN for "not used" parameters, ArduPilot holds
in whole seconds, .waypoints files that say their autopilot, KML in schema order."""

from __future__ import annotations

import dataclasses
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mission import encode
from mission.files import exports
from mission.errors import ExportError
from mission.frames import LocalFrame, utm_crs_wkt
from mission.build import VehicleConfig, build_mission
from tests.helpers import terrain_from_heights

HOME = np.array([-30.0, -30.0, 1400.0])
VIEWS = np.array([[-20.0, -20.0, 1440.0, 0.0, -90.0],
                  [20.0, -20.0, 1440.0, 90.0, -60.0],
                  [20.0, 20.0, 1445.0, 180.0, -45.0]])


@pytest.fixture(scope="module")
def frame():
    f0 = LocalFrame(utm_crs_wkt(-111.63, 40.27), 0.0, 0.0)
    e, n = f0.lonlat2enu(-111.63, 40.27)
    return LocalFrame(f0.crs_wkt, round(float(e), 2), round(float(n), 2))


@pytest.fixture(scope="module")
def flat():
    return terrain_from_heights(np.full((161, 161), 1400.0), 1.0, 40.0, margin=40.0)


def mission(terrain, frame, **kw):
    return build_mission(VIEWS, frame, terrain, HOME, 1400.0, VehicleConfig(**kw))


def with_holds(m, holds_s):
    """``m`` with the photo holds replaced (fractions of a second, as planned)."""
    s = m.sorties[0]
    wps = [dataclasses.replace(w, loiter_time_s=h) for w, h in zip(s.waypoints, holds_s)]
    return dataclasses.replace(m, sorties=[dataclasses.replace(s, waypoints=wps)])


def test_px4_holds_on_the_waypoint_not_in_a_nav_delay(flat, frame):
    m = mission(flat, frame, autopilot="px4")
    items = encode.px4_items(m, m.sorties[0])
    assert encode.NAV_DELAY not in [it.command for it in items]
    wps = [it for it in items if it.command == encode.NAV_WAYPOINT]
    holds = [w.loiter_time_s for w in m.sorties[0].waypoints]
    assert [it.param1 for it in wps] == pytest.approx(holds) and min(holds) > 0
    # Each photo: gimbal set before its waypoint (it turns on the way), the capture after.
    for w in m.sorties[0].waypoints:
        mine = [k for k, it in enumerate(items) if it.photo == w.photo]
        kinds = [items[k].command for k in mine]
        assert kinds == [encode.DO_GIMBAL_MANAGER_PITCHYAW, encode.NAV_WAYPOINT,
                         encode.IMAGE_START_CAPTURE]
        assert items[mine[1] + 1].command == encode.DO_CHANGE_SPEED


def test_not_used_parameters_are_nan_as_qgc_and_mavsdk_write_them(flat, frame):
    m = mission(flat, frame, autopilot="px4")
    items = encode.px4_items(m, m.sorties[0])
    takeoff = items[0]
    assert takeoff.command == encode.NAV_TAKEOFF and math.isnan(takeoff.param4)
    pitchyaw = [it for it in items if it.command == encode.DO_GIMBAL_MANAGER_PITCHYAW]
    assert pitchyaw and all(math.isnan(it.param3) and math.isnan(it.param4) for it in pitchyaw)
    assert all(math.isfinite(it.param1) and math.isfinite(it.param2) for it in pitchyaw)
    doc = json.loads(exports.qgc_plan(m, m.sorties[0]))
    plan_items = doc["mission"]["items"]
    assert plan_items[0]["params"][3] is None  # JSON null: QGC's NaN
    py = [it for it in plan_items if it["command"] == encode.DO_GIMBAL_MANAGER_PITCHYAW]
    assert all(it["params"][2] is None and it["params"][3] is None for it in py)
    text = exports.waypoints_file(m, m.sorties[0])
    assert "\tnan\t" in text
    ap = mission(flat, frame, autopilot="ardupilot")
    assert "nan" not in exports.waypoints_file(ap, ap.sorties[0])  # ArduPilot rejects NaN


def test_mavsdk_raw_items_are_the_px4_items(flat, frame):
    m = mission(flat, frame, autopilot="px4")
    raw = encode.mavsdk_raw_items(m, m.sorties[0])
    items = encode.px4_items(m, m.sorties[0])
    assert [r.command for r in raw] == [it.command for it in items]
    wp = next(k for k, it in enumerate(items) if it.command == encode.NAV_WAYPOINT)
    assert raw[wp].x == round(items[wp].x * 1e7) and raw[wp].param1 == items[wp].param1
    assert raw[0].current == 1 and all(r.current == 0 for r in raw[1:])


@pytest.mark.parametrize("hold_s,read_back_s", [(1.31, 2), (1.0, 1), (0.0, 0), (2.999, 3),
                                                 (1.0000001, 1)])
def test_ardupilot_holds_are_whole_seconds_rounded_up(flat, frame, hold_s, read_back_s):
    m = with_holds(mission(flat, frame, autopilot="ardupilot"), [hold_s] * 3)
    wps = [it for it in encode.ardupilot_items(m, m.sorties[0])
           if it.command == encode.NAV_WAYPOINT and it.photo >= 0]
    # AP_Mission keeps NAV_WAYPOINT's param1 as uint16 seconds: what we write is what it
    # reads back, and never shorter than planned.
    assert [it.param1 for it in wps] == [read_back_s] * 3
    assert all(it.param1 == int(it.param1) >= hold_s - 1e-6 for it in wps)


def test_waypoints_file_names_its_autopilot_and_refuses_px4_items_for_ardupilot(
        flat, frame, tmp_path):
    px4 = mission(flat, frame, autopilot="px4")
    with pytest.raises(ExportError, match="DO_GIMBAL_MANAGER_CONFIGURE.*ArduPilot refuses"):
        exports.waypoints_file(px4, px4.sorties[0], autopilot="ardupilot")
    ap = mission(flat, frame, autopilot="ardupilot")
    assert encode.px4_only_commands(encode.ardupilot_items(ap, ap.sorties[0])) == []
    exports.waypoints_file(ap, ap.sorties[0], autopilot="ardupilot")
    for m, name in ((px4, "mission_px4.waypoints"), (ap, "mission_ardupilot.waypoints")):
        out = tmp_path / m.vehicle.autopilot
        out.mkdir()
        names = {p.name for p in exports.write_exports(m, out, "t")}
        assert name in names and "mission.waypoints" not in names
    assert exports.named_autopilot(tmp_path / "survey_ardupilot.waypoints") == "ardupilot"
    assert exports.named_autopilot(tmp_path / "survey-px4.waypoints") == "px4"
    assert exports.named_autopilot(tmp_path / "survey.waypoints") is None


# The OGC KML 2.2 schema's element order for what the export writes: a Feature's
# children (kml:AbstractFeatureGroup), then each geometry's and style's.
KML_ORDER = {
    "Placemark": ["name", "visibility", "open", "address", "phoneNumber", "Snippet",
                  "description", "AbstractView", "TimePrimitive", "styleUrl", "Style",
                  "Region", "ExtendedData", "Point", "LineString", "Polygon"],
    "Document": ["name", "visibility", "open", "address", "phoneNumber", "Snippet",
                 "description", "AbstractView", "TimePrimitive", "styleUrl", "Style",
                 "Region", "ExtendedData", "Schema", "Placemark", "Folder"],
    "Point": ["extrude", "altitudeMode", "coordinates"],
    "LineString": ["extrude", "tessellate", "altitudeMode", "coordinates"],
    "Polygon": ["extrude", "tessellate", "altitudeMode", "outerBoundaryIs",
                "innerBoundaryIs"],
    "Style": ["IconStyle", "LabelStyle", "LineStyle", "PolyStyle", "BalloonStyle",
              "ListStyle"],
    "LineStyle": ["color", "colorMode", "width"],
    "PolyStyle": ["color", "colorMode", "fill", "outline"],
    "IconStyle": ["color", "colorMode", "scale", "heading", "Icon", "hotSpot"],
}


def schema_order_errors(kml: str) -> list[str]:
    """Elements out of the schema's order (or unknown to it) in ``kml``."""
    errors = []
    for el in ET.fromstring(kml).iter():
        tag = el.tag.split("}")[-1]
        if tag not in KML_ORDER:
            continue
        order = KML_ORDER[tag]
        kids = [c.tag.split("}")[-1] for c in el]
        unknown = [k for k in kids if k not in order]
        ranks = [order.index(k) for k in kids if k in order]
        if unknown or ranks != sorted(ranks):
            errors.append(f"{tag}: {kids}")
    return errors


def test_kml_elements_in_schema_order(flat, frame):
    m = mission(flat, frame)
    kml = exports.kml_file(m, m.sorties[0], "order")
    assert schema_order_errors(kml) == []
    bad = kml.replace("<description>", "<x/><description>", 1)
    assert schema_order_errors(bad)  # the check itself can fail
    swapped = ("<Placemark><name>a</name><styleUrl>#s</styleUrl><description>d</description>"
               "</Placemark>")
    assert schema_order_errors(f'<kml xmlns="http://www.opengis.net/kml/2.2">{swapped}</kml>')
