"""Mission exports: QGroundControl .plan, QGC WPL 110 .waypoints, KML, GeoJSON.

Each writer returns the file's text; :func:`write_exports` writes them (one file per
sortie when there are several: ``mission.plan``, or ``mission_1.plan``, ...), each
through a temporary name.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from mission.build import Mission, Sortie
from mission.encode import FRAME_GLOBAL_RELATIVE_ALT, RawItem, px4_only_commands, raw_items
from mission.errors import ExportError
from mission.files.atomic import write_text_atomic

FORMATS = ("plan", "waypoints", "kml", "geojson")
AUTOPILOTS = ("px4", "ardupilot")
_FIRMWARE = {"px4": 12, "ardupilot": 3}  # MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA
_VEHICLE_QUAD = 2


def _num(x: float):
    """JSON-friendly number: integers stay integers, floats rounded to 9 places, NaN
    ("not used") null, as QGroundControl writes it and MAVSDK's importer reads it."""
    if math.isnan(x):
        return None
    if float(x).is_integer() and abs(x) < 1e15:
        return int(x)
    return round(float(x), 9)


def qgc_plan(m: Mission, s: Sortie) -> str:
    """A QGroundControl plan file (JSON) of one sortie, as QGC writes it."""
    items = raw_items(m, s)
    if m.vehicle.autopilot == "ardupilot":
        items = items[1:]  # QGC keeps home apart, as plannedHomePosition
    out = []
    for k, it in enumerate(items, start=1):
        entry = {"autoContinue": bool(it.autocontinue), "command": it.command,
                 "doJumpId": k, "frame": it.frame,
                 "params": [_num(p) for p in it.params], "type": "SimpleItem"}
        if it.frame == FRAME_GLOBAL_RELATIVE_ALT:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": _num(it.z),
                          "AltitudeMode": 1})
        out.append(dict(sorted(entry.items())))
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [{
            "inclusion": True, "polygon": [[_num(lat), _num(lon)]
                                           for lon, lat in m.geofence_lonlat_deg],
            "version": 1}], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": _num(m.vehicle.cruise_speed_m_s),
            "firmwareType": _FIRMWARE[m.vehicle.autopilot],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _num(m.vehicle.cruise_speed_m_s),
            "items": out,
            "plannedHomePosition": [_num(m.home_lat_deg), _num(m.home_lon_deg),
                                    _num(round(m.home_alt_amsl_m, 3))],
            "vehicleType": _VEHICLE_QUAD,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n"


def _wpl_num(x: float) -> str:
    if math.isnan(x):
        return "nan"  # "not used": MAVProxy writes and reads it so (float("nan"))
    return f"{x:.8f}" if not float(x).is_integer() else f"{x:.6f}"


def waypoints_name(autopilot: str, sortie: int | None = None) -> str:
    """The file name of a .waypoints export, which says the autopilot it is for (the
    format has no field for it): ``mission_px4.waypoints``, ``mission_ardupilot_2...``."""
    return f"mission_{autopilot}{'' if sortie is None else f'_{sortie}'}.waypoints"


def named_autopilot(path: Path) -> str | None:
    """The autopilot a file name says it is for (``px4`` or ``ardupilot``), or None."""
    words = set(re.split(r"[^a-z0-9]+", path.stem.lower()))
    named = [a for a in AUTOPILOTS if a in words]
    return named[0] if len(named) == 1 else None


def waypoints_file(m: Mission, s: Sortie, autopilot: str | None = None) -> str:
    """QGC WPL 110 text (tab separated) as Mission Planner and MAVProxy load it; item 0
    is home (AMSL, frame GLOBAL), the rest numbered from 1.

    ``autopilot`` is the one the file is for (default: the mission's). A mission encoded
    for PX4 holds gimbal-manager commands that ArduPilot refuses at upload
    (DO_GIMBAL_MANAGER_CONFIGURE): it is not written for ArduPilot (ExportError).
    """
    items = raw_items(m, s)
    target = autopilot or m.vehicle.autopilot
    px4_only = px4_only_commands(items)
    if target == "ardupilot" and px4_only:
        raise ExportError(
            f"this mission is encoded for {m.vehicle.autopilot} ({', '.join(px4_only)}), "
            f"which ArduPilot refuses at upload; set vehicle.autopilot: ardupilot in the "
            f"site file to export for ArduPilot")
    if m.vehicle.autopilot != "ardupilot":
        from mission.encode import FRAME_GLOBAL, NAV_WAYPOINT
        home = RawItem(0, FRAME_GLOBAL, NAV_WAYPOINT, 1, 1, 0, 0, 0, 0, m.home_lat_deg,
                       m.home_lon_deg, m.home_alt_amsl_m)
        items = [home] + [RawItem(k + 1, *[getattr(it, f) for f in (
            "frame", "command")], 0, it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, it.x, it.y, it.z, it.photo) for k, it in enumerate(items)]
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command)]
                               + [_wpl_num(p) for p in it.params] + [str(it.autocontinue)]))
    return "\n".join(lines) + "\n"


def _photo_rows(s: Sortie):
    return [w for w in s.waypoints if w.photo >= 0]


def kml_file(m: Mission, s: Sortie, name: str, view_length_m: float = 10.0) -> str:
    """KML: camera positions, their view directions, the tour and the fence
    (altitudes absolute, AMSL; opens in Google Earth). Children in the order of the
    OGC KML 2.2 schema (a Feature's name, description, styleUrl, then its geometry),
    so strict validators accept it."""
    def coord(lon, lat, alt):
        return f"{lon:.8f},{lat:.8f},{alt:.2f}"

    marks = []
    tour = [coord(m.home_lon_deg, m.home_lat_deg, m.home_alt_amsl_m)]
    for k, w in enumerate(s.waypoints, start=1):
        tour.append(coord(w.lon_deg, w.lat_deg, w.alt_amsl_m))
        if w.photo < 0:
            marks.append(
                f"<Placemark><name>waypoint {k}</name><description>pass-through (no photo), "
                f"{w.alt_rel_m:.1f} m above home</description><styleUrl>#transit</styleUrl>"
                f"<Point><altitudeMode>absolute</altitudeMode><coordinates>"
                f"{coord(w.lon_deg, w.lat_deg, w.alt_amsl_m)}</coordinates></Point></Placemark>")
            continue
        az = math.radians(w.yaw_deg + w.gimbal_yaw_deg)
        el = math.radians(w.gimbal_pitch_deg)
        # End of the view ray: metres east/north/up converted with the local scale.
        d_e, d_n = math.sin(az) * math.cos(el), math.cos(az) * math.cos(el)
        lat_end = w.lat_deg + view_length_m * d_n / 111_320.0
        lon_end = w.lon_deg + view_length_m * d_e / (111_320.0 * math.cos(math.radians(
            w.lat_deg)))
        alt_end = w.alt_amsl_m + view_length_m * math.sin(el)
        marks.append(
            f"<Placemark><name>photo {w.photo}</name>"
            f"<description>yaw {w.yaw_deg:.1f} deg, gimbal pitch {w.gimbal_pitch_deg:.1f} deg, "
            f"{w.alt_rel_m:.1f} m above home</description><styleUrl>#camera</styleUrl>"
            f"<Point><altitudeMode>absolute"
            f"</altitudeMode><coordinates>{coord(w.lon_deg, w.lat_deg, w.alt_amsl_m)}"
            f"</coordinates></Point></Placemark>")
        marks.append(
            f"<Placemark><name>view {w.photo}</name><styleUrl>#view</styleUrl><LineString>"
            f"<altitudeMode>absolute</altitudeMode><coordinates>"
            f"{coord(w.lon_deg, w.lat_deg, w.alt_amsl_m)} {coord(lon_end, lat_end, alt_end)}"
            f"</coordinates></LineString></Placemark>")
    tour.append(coord(m.home_lon_deg, m.home_lat_deg, m.home_alt_amsl_m))
    fence = " ".join(f"{lon:.8f},{lat:.8f},0" for lon, lat in
                     list(m.geofence_lonlat_deg) + [m.geofence_lonlat_deg[0]])
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        f"<name>{escape(name)}</name>"
        '<Style id="camera"><IconStyle><scale>0.6</scale></IconStyle></Style>'
        + ('<Style id="transit"><IconStyle><scale>0.3</scale></IconStyle></Style>'
           if any(w.photo < 0 for w in s.waypoints) else "")  # golden files keep theirs
        + '<Style id="view"><LineStyle><color>ff0000ff</color><width>2</width></LineStyle>'
        '</Style>'
        '<Style id="tour"><LineStyle><color>ffffff00</color><width>2</width></LineStyle></Style>'
        '<Style id="fence"><LineStyle><color>ff00a5ff</color></LineStyle><PolyStyle>'
        '<fill>0</fill></PolyStyle></Style>'
        f"<Placemark><name>home</name><Point><altitudeMode>absolute</altitudeMode>"
        f"<coordinates>{coord(m.home_lon_deg, m.home_lat_deg, m.home_alt_amsl_m)}"
        f"</coordinates></Point></Placemark>"
        + "".join(marks)
        + f"<Placemark><name>tour</name><styleUrl>#tour</styleUrl><LineString>"
        f"<altitudeMode>absolute</altitudeMode><coordinates>{' '.join(tour)}</coordinates>"
        f"</LineString></Placemark>"
        f"<Placemark><name>geofence</name><styleUrl>#fence</styleUrl><Polygon>"
        f"<outerBoundaryIs><LinearRing><coordinates>{fence}</coordinates></LinearRing>"
        f"</outerBoundaryIs></Polygon></Placemark>"
        "</Document></kml>\n")


def geojson_file(m: Mission, s: Sortie, roi_lonlat_deg: np.ndarray | None = None) -> str:
    """GeoJSON FeatureCollection: photo points (with their angles), the tour, fence, ROI."""
    feats = []
    for w in _photo_rows(s):
        feats.append({"type": "Feature", "geometry": {
            "type": "Point", "coordinates": [round(w.lon_deg, 9), round(w.lat_deg, 9),
                                             round(w.alt_amsl_m, 3)]},
            "properties": {"kind": "photo", "photo": w.photo,
                           "alt_amsl_m": round(w.alt_amsl_m, 3),
                           "alt_rel_m": round(w.alt_rel_m, 3), "yaw_deg": w.yaw_deg,
                           "gimbal_pitch_deg": w.gimbal_pitch_deg,
                           "gimbal_yaw_deg": w.gimbal_yaw_deg,
                           "loiter_time_s": w.loiter_time_s}})
    for k, w in enumerate(s.waypoints, start=1):
        if w.photo < 0:  # pass-through: terrain following, take-off and return legs
            feats.append({"type": "Feature", "geometry": {
                "type": "Point", "coordinates": [round(w.lon_deg, 9), round(w.lat_deg, 9),
                                                 round(w.alt_amsl_m, 3)]},
                "properties": {"kind": "waypoint", "waypoint": k,
                               "alt_amsl_m": round(w.alt_amsl_m, 3),
                               "alt_rel_m": round(w.alt_rel_m, 3)}})
    line = [[m.home_lon_deg, m.home_lat_deg, m.home_alt_amsl_m]] + \
        [[round(w.lon_deg, 9), round(w.lat_deg, 9), round(w.alt_amsl_m, 3)]
         for w in s.waypoints] + [[m.home_lon_deg, m.home_lat_deg, m.home_alt_amsl_m]]
    feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": line},
                  "properties": {"kind": "tour", "distance_m": round(s.distance_m, 2),
                                 "flight_time_s": round(s.flight_time_s, 1)}})
    ring = [[lon, lat] for lon, lat in m.geofence_lonlat_deg]
    feats.append({"type": "Feature", "geometry": {"type": "Polygon",
                                                  "coordinates": [ring + ring[:1]]},
                  "properties": {"kind": "geofence"}})
    if roi_lonlat_deg is not None:
        r = [[float(a), float(b)] for a, b in roi_lonlat_deg]
        feats.append({"type": "Feature", "geometry": {"type": "Polygon",
                                                      "coordinates": [r + r[:1]]},
                      "properties": {"kind": "roi"}})
    return json.dumps({"type": "FeatureCollection", "features": feats}, indent=1) + "\n"


def render(m: Mission, s: Sortie, fmt: str, name: str, roi_lonlat_deg=None,
           autopilot: str | None = None) -> str:
    """The text of one export; ``autopilot`` is the one a .waypoints file is for."""
    if fmt == "plan":
        return qgc_plan(m, s)
    if fmt == "waypoints":
        return waypoints_file(m, s, autopilot)
    if fmt == "kml":
        return kml_file(m, s, name)
    if fmt == "geojson":
        return geojson_file(m, s, roi_lonlat_deg)
    raise ValueError(f"format {fmt!r}: use one of {', '.join(FORMATS)}")


_SUFFIX = {"plan": "mission.plan", "waypoints": "mission.waypoints", "kml": "mission.kml",
           "geojson": "plan.geojson"}


def write_exports(m: Mission, out_dir: Path, name: str, roi_lonlat_deg=None,
                  prefix: str = "") -> list[Path]:
    """Write every format for every sortie into ``out_dir``; returns the paths."""
    paths = []
    many = len(m.sorties) > 1
    for fmt in FORMATS:
        stem, ext = _SUFFIX[fmt].split(".")
        for k, s in enumerate(m.sorties, start=1):
            fname = f"{prefix}{stem}{f'_{k}' if many else ''}.{ext}"
            if fmt == "waypoints":
                fname = prefix + waypoints_name(m.vehicle.autopilot, k if many else None)
            path = out_dir / fname
            write_text_atomic(path, render(m, s, fmt, f"{name} sortie {k}", roi_lonlat_deg))
            paths.append(path)
    return paths


def export_plan_file(plan_path: str | Path, fmt: str, out_path: str | Path,
                     site_path: str | Path | None = None, plan_name: str = "optimized"
                     ) -> list[Path]:
    """Re-export one plan of a ``plan.json`` as a mission file (one per sortie).

    The site file (for the terrain, the frame, home and vehicle) defaults to the one the
    plan file names. The plan's images are flown in the order they are stored.
    """
    from mission.build import build_mission
    from mission.errors import ConfigError, InputFileError
    from mission.files.planfile import read_plans
    from mission.site import load_site

    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
    plan_path, out_path = Path(plan_path), Path(out_path)
    if not plan_path.is_file():
        raise InputFileError(f"{plan_path}: plan file not found")
    if out_path.is_dir():
        raise InputFileError(f"{out_path}: is a folder; give a file name")
    if not out_path.parent.is_dir():
        raise InputFileError(f"{out_path}: folder not found ({out_path.parent}); create it "
                             f"first")
    if site_path is None:
        try:
            site_path = json.loads(plan_path.read_text(encoding="utf-8"))["site"]["file"]
        except (OSError, ValueError, KeyError, TypeError):
            raise ConfigError(f"{plan_path}: names no site file; pass --site SITE.yaml") \
                from None
    bundle = load_site(site_path)
    plans = read_plans(plan_path, bundle.frame)
    if plan_name not in plans:
        raise ConfigError(f"{plan_path}: no plan {plan_name!r}; it has {', '.join(plans)}")
    s = bundle.site
    m = build_mission(plans[plan_name], bundle.frame, s.terrain, s.home_enu_m,
                      bundle.home_alt_amsl_m, bundle.config.vehicle, s.bounds()[:2])
    named = named_autopilot(out_path)
    if fmt == "waypoints" and named is not None and named != m.vehicle.autopilot:
        raise ExportError(f"{out_path}: the name says {named}, but the site's vehicle is "
                          f"{m.vehicle.autopilot}; " + (
                              "set vehicle.autopilot: ardupilot in the site file"
                              if named == "ardupilot" else "name the file for ardupilot"))
    roi_ll = np.stack(bundle.frame.enu2lonlat(*s.terrain.roi_enu_m.T), axis=1)
    paths = []
    for k, srt in enumerate(m.sorties, start=1):
        path = out_path if len(m.sorties) == 1 else out_path.with_name(
            f"{out_path.stem}_{k}{out_path.suffix}")
        write_text_atomic(path, render(m, srt, fmt, f"{s.name} {plan_name} sortie {k}", roi_ll,
                                       named))
        paths.append(path)
    return paths
