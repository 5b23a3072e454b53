"""Photos (JPEG, TIFF, PNG; Pillow): GPS EXIF, vendor XMP, capture time; a folder of them.

A folder is read photo by photo: a file that cannot be read (truncated, empty, not an
image) or that has a position but no altitude is skipped and named in the notes and on
the console; the folder fails only when no photo is left. The console gets one summary
line: photos read, skipped (why), with attitude from tags, assumed nadir.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

from mission.errors import InputFileError
from mission.logs.common import (ExecutedPose, NoPoseError, PoseLog, finish, iso_utc)
from mission.logs.jpeg import trailer_bytes
from mission.logs.xmp import dji_fields, num, tag_attitude, xmp_fields

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".tif", ".tiff", ".png")
_STAMP = re.compile(r"(\d{14})(\d{2})?Z")
NADIR_NOTE = "no camera attitude in its tags: nadir assumed"
NO_POSITION = "no GPS position in its tags"


def photo_time_s(path: Path, exif: dict) -> tuple[float | None, bool]:
    """(seconds since the epoch, is_utc) of a photo.

    A file name holding a UTC stamp ``YYYYmmddHHMMSS[cc]Z`` (as CanberraUAV's camera
    names its frames) wins; else EXIF DateTimeOriginal + SubSecTimeOriginal, in UTC when
    OffsetTimeOriginal is given, else camera-clock time (the clock offset corrects it).
    """
    m = _STAMP.search(path.stem)
    if m:
        t = datetime.strptime(m.group(1), "%Y%m%d%H%M%S").replace(tzinfo=timezone.utc)
        return t.timestamp() + (int(m.group(2)) / 100.0 if m.group(2) else 0.0), True
    dt = exif.get("DateTimeOriginal") or exif.get("DateTime")
    if not dt:
        return None, False
    try:
        t = datetime.strptime(str(dt).strip("\x00 "), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None, False
    sub = str(exif.get("SubsecTimeOriginal") or "").strip("\x00 ")
    frac = float("0." + sub) if sub.isdigit() else 0.0
    off = str(exif.get("OffsetTimeOriginal") or "").strip("\x00 ")
    mo = re.fullmatch(r"([+-])(\d\d):(\d\d)", off)
    if mo:
        sign = 1 if mo.group(1) == "+" else -1
        tz = timezone(sign * timedelta(hours=int(mo.group(2)), minutes=int(mo.group(3))))
        return t.replace(tzinfo=tz).timestamp() + frac, True
    return t.replace(tzinfo=timezone.utc).timestamp() + frac, False


def _dms(v, ref) -> float | None:
    try:
        d, m, s = (float(x) for x in v)
    except (TypeError, ValueError):
        return None
    x = d + m / 60.0 + s / 3600.0
    return -x if str(ref).strip("\x00 ").upper() in ("S", "W") else x


def _check_complete(path: Path) -> None:
    """A file named .jpg must be a JPEG whose image is whole; what follows the image (a
    DJI thermal block, a motion photo's video) is no concern of ours."""
    if path.suffix.lower() in (".jpg", ".jpeg"):
        trailer_bytes(path)


def read_photo_tags(path: Path) -> dict:
    """EXIF (named), GPS and XMP tags of one photo: ``xmp`` holds the DJI properties by
    bare name, ``xmp_all`` every simple property as ``prefix:Name``."""
    from PIL import ExifTags, Image
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise OSError("empty file")
        _check_complete(path)
        with Image.open(path) as im:
            exif = im.getexif()
            named = {ExifTags.TAGS.get(k, str(k)): v for k, v in exif.items()}
            named.update({ExifTags.TAGS.get(k, str(k)): v
                          for k, v in exif.get_ifd(ExifTags.IFD.Exif).items()})
            gps = {ExifTags.GPSTAGS.get(k, str(k)): v
                   for k, v in exif.get_ifd(ExifTags.IFD.GPSInfo).items()}
            xmp = im.info.get("xmp") or im.info.get("XML:com.adobe.xmp") or b""
            if not xmp and hasattr(im, "tag_v2"):
                xmp = im.tag_v2.get(700, b"")  # TIFF XMLPacket
            size = im.size
    except InputFileError:
        raise
    except Exception as exc:  # Pillow raises many types (OSError, SyntaxError, struct.error)
        raise InputFileError(f"{path}: cannot read as a photo ({exc})") from None
    if isinstance(xmp, bytes):
        xmp = xmp.decode("utf-8", "replace")
    if not gps or "DateTimeOriginal" not in named:
        # GDAL-written TIFFs keep EXIF as GDAL metadata (tag 42112), which Pillow skips.
        g_exif, g_gps = _gdal_exif(path)
        named = {**g_exif, **named}
        gps = gps or g_gps
    fields = xmp_fields(str(xmp))
    return {"exif": named, "gps": gps, "xmp": dji_fields(fields), "xmp_all": fields,
            "size_px": size}


def _gdal_exif(path: Path) -> tuple[dict, dict]:
    """EXIF and GPS tags as GDAL reports them (``EXIF_GPSLatitude`` = "(24) (40) (49.0)")."""
    import warnings

    import rasterio
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # photos carry no geotransform
            with rasterio.open(path) as src:
                tags = src.tags()
    except rasterio.errors.RasterioError:
        return {}, {}
    exif, gps = {}, {}
    for k, v in tags.items():
        if not k.startswith("EXIF_"):
            continue
        name = k[5:]
        nums = re.findall(r"\(([-+0-9.eE]+)\)", v)
        val = tuple(float(x) for x in nums) if nums else v
        if isinstance(val, tuple) and len(val) == 1:
            val = val[0]
        if name.startswith("GPS"):
            if name == "GPSAltitudeRef":
                val = 1 if v.strip() in ("0x01", "1") else 0
            gps[name] = val
        else:
            exif[name] = val
    return exif, gps


@dataclass(frozen=True)
class PhotoRead:
    """One photo: its own pose (or None), UTC time (or None), what to say about it."""

    pose: ExecutedPose | None
    t_unix_s: float | None
    time_is_utc: bool
    attitude_from_tags: bool
    notes: tuple[str, ...]


def _altitudes(gps: dict, xmp: dict) -> tuple[float | None, float | None]:
    amsl = num(xmp, "drone-dji:AbsoluteAltitude")
    if amsl is None and "GPSAltitude" in gps:
        try:
            amsl = float(gps["GPSAltitude"])
        except (TypeError, ValueError):
            amsl = None
        if amsl is not None and gps.get("GPSAltitudeRef", b"\x00") in (1, b"\x01"):
            amsl = -amsl
    return amsl, num(xmp, "drone-dji:RelativeAltitude")


def read_photo(path: Path, clock_offset_s: float = 0.0) -> PhotoRead:
    """The pose a photo's own tags give (None without a GPS position), and its time."""
    tags = read_photo_tags(path)
    exif, gps, xmp = tags["exif"], tags["gps"], tags["xmp_all"]
    t, is_utc = photo_time_s(path, exif)
    if t is not None and not is_utc:
        t += clock_offset_s
    lat = _dms(gps.get("GPSLatitude"), gps.get("GPSLatitudeRef", "N"))
    lon = _dms(gps.get("GPSLongitude"), gps.get("GPSLongitudeRef", "E"))
    if lat is None or lon is None:
        lat = num(xmp, "drone-dji:GpsLatitude")
        lon = num(xmp, "drone-dji:GpsLongtitude") or num(xmp, "drone-dji:GpsLongitude")
    found = tag_attitude(xmp)
    notes = []
    if found is None:
        dirn = num(gps, "GPSImgDirection")
        (az, el, roll), src = ((dirn or 0.0) % 360.0, -90.0, 0.0), "EXIF (nadir assumed)"
        notes.append(f"{path.name}: {NADIR_NOTE}")
    else:
        (az, el, roll), src = found
    if lat is None or lon is None or (lat == 0 and lon == 0):
        return PhotoRead(None, t, is_utc, found is not None, tuple(notes))
    amsl, rel = _altitudes(gps, xmp)
    pose = ExecutedPose(t, lat, lon, amsl, rel, az, el, roll, f"photo {src}", path.name)
    return PhotoRead(pose, t, is_utc, found is not None, tuple(notes))


def list_photos(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).iterdir()
                  if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES)


class _Tally:
    """Counts and notes of a folder as it is read."""

    def __init__(self, n: int):
        self.n, self.skipped, self.tags, self.nadir, self.from_log = n, {}, 0, 0, 0
        self.notes, self.console, self.not_utc = [], [], []

    def skip(self, name: str, reason: str, why: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1
        line = f"{name}: {why}: skipped"
        self.notes.append(line)
        self.console.append(f"warning: {line}")

    def summary(self) -> str:
        k = sum(self.skipped.values())
        why = f" ({', '.join(f'{v} {r}' for r, v in self.skipped.items())})" if k else ""
        log = f", {self.from_log} with attitude from the log" if self.from_log else ""
        return (f"{self.n} photos read, {k} skipped{why}, {self.tags} with attitude from "
                f"tags{log}, {self.nadir} assumed nadir")


def _one(p: Path, clock_offset_s: float, log: PoseLog | None, tally: _Tally):
    """The pose of one photo of a folder, or None (the tally says why)."""
    try:
        got = read_photo(p, clock_offset_s)
    except InputFileError as exc:
        # the kind (truncated, not a JPEG) goes in the summary, the why on its own line
        tally.skip(p.name, getattr(exc, "kind", "unreadable"), str(exc).split(": ", 1)[-1])
        return None
    if got.t_unix_s is not None and not got.time_is_utc:
        tally.not_utc.append(p.name)
    if log is None:
        return _own(p, got, tally)
    track = log.track
    if got.t_unix_s is None:
        tally.skip(p.name, "without a capture time", "no capture time to look up in the log")
        return None
    pose = track.pose_at(got.t_unix_s, f"photo time + {log.kind} track", p.name)
    if pose is None:
        lo, hi = track.span_s
        tally.skip(p.name, "out of the log's time span",
                   f"time {iso_utc(got.t_unix_s)} outside the log ({iso_utc(lo)} to "
                   f"{iso_utc(hi)}); try --clock-offset-s")
        return None
    own = got.pose
    if own is not None and "gimbal" in own.source:
        # the photo knows its gimbal: keep its camera angles, the log's position
        pose = replace(pose, azimuth_deg=own.azimuth_deg, elevation_deg=own.elevation_deg,
                       roll_deg=own.roll_deg, source=pose.source + " + photo gimbal")
    own_gimbal = own is not None and "gimbal" in own.source
    tally.tags += own_gimbal
    tally.from_log += not own_gimbal
    return pose


def _own(p: Path, got: PhotoRead, tally: _Tally):
    """A photo scored by its own tags alone."""
    if got.pose is None:
        tally.skip(p.name, "without a position", NO_POSITION)
        return None
    if got.pose.alt_amsl_m is None and got.pose.alt_rel_m is None:
        tally.skip(p.name, "without an altitude",
                   "GPS position but no altitude (no GPSAltitude, no XMP altitude)")
        return None
    tally.notes.extend(got.notes)
    tally.tags += got.attitude_from_tags
    tally.nadir += not got.attitude_from_tags
    return got.pose


def utc_assumed_note(names: list[str], clock_offset_s: float) -> str:
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return (f"{shown}: capture time without an offset tag (OffsetTimeOriginal): camera clock "
            f"taken as UTC{f' {clock_offset_s:+g} s' if clock_offset_s else ''} "
            f"(UTC assumed; --clock-offset-s corrects it)")


def read_photos(folder: Path, clock_offset_s: float = 0.0,
                log: PoseLog | None = None) -> PoseLog:
    """Poses of a folder of photos; with ``log``, each photo's time is looked up in its
    track (the log is the authority on position and attitude, as a geotagger takes it)."""
    photos = list_photos(folder)
    if not photos:
        raise NoPoseError(f"{folder}: no photos (looked for {', '.join(PHOTO_SUFFIXES)})")
    if log is not None and log.track is None:
        raise NoPoseError(f"{log.path}: no position track to match the photos of {folder} to")
    tally = _Tally(len(photos))
    poses = [x for x in (_one(p, clock_offset_s, log, tally) for p in photos) if x is not None]
    if tally.not_utc:
        tally.notes.append(utc_assumed_note(tally.not_utc, clock_offset_s))
    summary = tally.summary()
    kind = "photos" if log is None else f"photos+{log.kind}"
    return finish(Path(folder), kind, poses, log.track if log else None,
                  [summary] + tally.notes, track_expected=log is not None,
                  console=tally.console + [summary])


def read_one_photo(path: Path, clock_offset_s: float = 0.0) -> PoseLog:
    """A single photo given as the source."""
    got = read_photo(path, clock_offset_s)
    notes = list(got.notes)
    if got.t_unix_s is not None and not got.time_is_utc:
        notes.append(utc_assumed_note([path.name], clock_offset_s))
    pose = got.pose
    if pose is None:
        notes.append(f"{path.name}: {NO_POSITION}")
    elif pose.alt_amsl_m is None and pose.alt_rel_m is None:
        notes.append(f"{path.name}: GPS position but no altitude (no GPSAltitude, no XMP "
                     f"altitude)")
        pose = None
    return finish(path, "photo", [pose] if pose else [], None, notes, track_expected=False)
