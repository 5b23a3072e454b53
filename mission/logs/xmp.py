"""Camera attitude from the XMP tags drone and camera vendors document.

- DJI: ``drone-dji:GimbalPitchDegree``, ``GimbalYawDegree``, ``GimbalRollDegree``: the
  gimbal in the earth frame, pitch -90 nadir;
- Parrot (Anafi): ``drone-parrot:CameraPitchDegree``, ``CameraYawDegree``,
  ``CameraRollDegree``: the camera in the earth frame, pitch -90 nadir;
- Skydio: ``drone-skydio:CameraOrientationNED`` {``Pitch``, ``Yaw``, ``Roll``}: the
  camera in NED, pitch -90 nadir;
- senseFly, MicaSense, Parrot Sequoia (Pix4D's ``Camera`` namespace): ``Camera:Yaw``,
  ``Camera:Pitch``, ``Camera:Roll`` in Pix4D's convention: pitch 0 nadir, 90 looking
  forward; yaw 0 with the image top to the north;
- vehicle only, camera fixed looking down: DJI ``drone-dji:FlightRollDegree``,
  ``FlightPitchDegree``, ``FlightYawDegree``; MicaSense's irradiance sensor ``DLS:Yaw``,
  ``DLS:Pitch``, ``DLS:Roll`` (radians).

Namespaces are matched by their usual prefixes (as every vendor writes them).
"""

from __future__ import annotations

import math
import re

from mission.logs.common import camera_attitude_deg

_ATTR = re.compile(r'([A-Za-z][\w.-]*):(\w+)="([^"]*)"')
_ELEM = re.compile(r"<([A-Za-z][\w.-]*):(\w+)>([^<]*)</\1:\2>")
_STRUCT = re.compile(r"<drone-skydio:(\w+)\b([^>]*?)(/>|>(.*?)</drone-skydio:\1>)", re.S)


def xmp_fields(xmp: str) -> dict[str, str]:
    """``prefix:Name`` -> value of an XMP packet's simple properties (attributes or
    elements); Skydio's orientation structs as ``drone-skydio:Struct/Field``."""
    out = {f"{p}:{k}": v for p, k, v in _ATTR.findall(xmp)}
    out.update({f"{p}:{k}": v.strip() for p, k, v in _ELEM.findall(xmp)})
    for name, attrs, _, inner in _STRUCT.findall(xmp):
        body = attrs + (inner or "")
        for p, k, v in _ATTR.findall(body) + _ELEM.findall(body):
            if p == "drone-skydio":
                out[f"drone-skydio:{name}/{k}"] = v.strip()
    return out


def dji_fields(fields: dict[str, str]) -> dict[str, str]:
    """The ``drone-dji`` properties by their bare names."""
    return {k.split(":", 1)[1]: v for k, v in fields.items() if k.startswith("drone-dji:")}


def num(d: dict, key: str) -> float | None:
    try:
        v = float(str(d[key]).strip())
    except (KeyError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _three(x: dict, a: str, b: str, c: str):
    return num(x, a), num(x, b), num(x, c)


def tag_attitude(x: dict[str, str]) -> tuple[tuple[float, float, float], str] | None:
    """((azimuth, elevation, roll), which tags) of the camera, or None when the tags hold
    no attitude. ``x`` as :func:`xmp_fields` returns it."""
    gp, gy, gr = _three(x, "drone-dji:GimbalPitchDegree", "drone-dji:GimbalYawDegree",
                        "drone-dji:GimbalRollDegree")
    if gp is not None and gy is not None:
        return (gy % 360.0, gp, gr or 0.0), "XMP DJI gimbal"
    cp, cy, cr = _three(x, "drone-parrot:CameraPitchDegree", "drone-parrot:CameraYawDegree",
                        "drone-parrot:CameraRollDegree")
    if cp is not None and cy is not None:
        return (cy % 360.0, cp, cr or 0.0), "XMP Parrot camera gimbal"
    sp, sy, sr = _three(x, "drone-skydio:CameraOrientationNED/Pitch",
                        "drone-skydio:CameraOrientationNED/Yaw",
                        "drone-skydio:CameraOrientationNED/Roll")
    if sp is not None and sy is not None:
        return (sy % 360.0, sp, sr or 0.0), "XMP Skydio camera gimbal"
    pp, py, pr = _three(x, "Camera:Pitch", "Camera:Yaw", "Camera:Roll")
    if pp is not None and py is not None:  # Pix4D: pitch 0 is nadir
        return (py % 360.0, pp - 90.0, pr or 0.0), "XMP Camera (Pix4D) gimbal"
    return _body_attitude(x)


def _body_attitude(x: dict[str, str]):
    """A camera fixed to a body whose attitude the tags give."""
    fr, fp, fy = _three(x, "drone-dji:FlightRollDegree", "drone-dji:FlightPitchDegree",
                        "drone-dji:FlightYawDegree")
    if fy is not None:
        return camera_attitude_deg(fr or 0.0, fp or 0.0, fy), "XMP DJI flight (fixed camera)"
    dr, dp, dy = _three(x, "DLS:Roll", "DLS:Pitch", "DLS:Yaw")
    if dy is not None:  # radians
        return (camera_attitude_deg(math.degrees(dr or 0.0), math.degrees(dp or 0.0),
                                    math.degrees(dy)), "XMP MicaSense DLS (fixed camera)")
    return None
