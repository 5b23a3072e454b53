"""ArduPilot DataFlash (``.bin``, pymavlink's DFReader): CAM/TRIG with MNT, and the track.

Fields are taken by the names each log's own FMT records declare, which changed over
ArduPilot's releases (from its LogStructure definitions):

- times: ``TimeUS`` (3.3+) or ``TimeMS`` (3.2); in 3.2's GPS ``TimeMS`` is the GPS time of
  week and ``T`` the boot time, later ``GMS``/``GWk``;
- CAM/TRIG: ``Roll,Pitch,Yaw`` (to 4.0) or ``R,P,Y``; ``Img`` from 4.1 (else the count);
  ``RelAlt`` from 3.2, ``GPSAlt`` from 3.5; no boot time at all in 3.2;
- POS from 3.4 (``RelAlt``, later ``RelHomeAlt``), else the GPS positions are the track;
- MNT from 4.3 (``Roll``, ``Pitch``, ``YawB``, earth-frame ``YawE``). CAM's angles are the
  *vehicle's*; the photo's mount is logged right *after* its CAM with the same timestamp.
  A servo mount (``MNT1_TYPE 1`` in the log's PARM records) logs its demanded body-frame
  servo angles (:mod:`mission.mount`): the camera is the vehicle turned by them, clamped
  to the servo limits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mission.errors import InputFileError
from mission.frames import gps_to_unix_s
from mission.logs.common import (FIXED_CAMERA_NOTE, Captured, ExecutedPose, PoseLog,
                                 camera_attitude_deg, ends_early_note, finish, make_track)
from mission.mount import ardupilot_mount, servo_camera

FMT_HEAD = b"\xa3\x95\x80"
SAME_INSTANT_S = 1e-6
MOUNT_WINDOW_S = 1.0


def _field(m, *names, default=None):
    """The first of ``names`` that this record's FMT declares."""
    have = m.get_fieldnames() if hasattr(m, "get_fieldnames") else m._fieldnames
    for n in names:
        if n in have:
            return getattr(m, n)
    return default


def _boot_s(m) -> float | None:
    us = _field(m, "TimeUS")
    if us is not None:
        return us / 1e6
    ms = _field(m, "TimeMS")
    return None if ms is None else ms / 1e3


class _Scan:
    """The records of interest, in file order."""

    def __init__(self):
        self.gps_clock, self.gps_pos, self.pos, self.att, self.mnt = [], [], [], [], []
        self.cams = []  # (type, record, boot s or None, index into mnt at that point)
        self.last_boot_s = 0.0
        self.params: dict[str, float] = {}

    def add(self, m) -> None:
        typ = m.get_type()
        if typ == "PARM":
            self.params[str(m.Name)] = float(m.Value)
            return
        if typ == "GPS":
            self._gps(m)
            return
        t = _boot_s(m)
        if t is not None:
            self.last_boot_s = max(self.last_boot_s, t)
        if typ == "POS":
            self.pos.append((t, m.Lat, m.Lng, m.Alt, _field(m, "RelHomeAlt", "RelAlt",
                                                           default=np.nan)))
        elif typ == "ATT":
            self.att.append((t, m.Roll, m.Pitch, m.Yaw))
        elif typ == "MNT":
            self.mnt.append((t, m.Pitch, _field(m, "YawE", default=np.nan),
                             _field(m, "Roll", default=0.0), _field(m, "YawB", default=0.0)))
        elif typ in ("CAM", "TRIG"):
            self.cams.append((typ, m, t, len(self.mnt)))

    def _gps(self, m) -> None:
        if "T" in m._fieldnames and "Week" in m._fieldnames:  # 3.2: TimeMS is GPS time
            boot, week, ms = m.T / 1e3, m.Week, m.TimeMS
        else:
            boot, week, ms = _boot_s(m), _field(m, "GWk", default=0), _field(m, "GMS", default=0)
        if boot is None:
            return
        self.last_boot_s = max(self.last_boot_s, boot)
        if week > 0:
            self.gps_clock.append((boot, gps_to_unix_s(week, ms)))
        if m.Status >= 3 and (m.Lat or m.Lng):
            self.gps_pos.append((boot, m.Lat, m.Lng, m.Alt, _field(m, "RelAlt", default=np.nan)))


def read_dataflash(path: Path) -> PoseLog:
    """Captures (CAM or TRIG with MNT) and track (POS or GPS, ATT, MNT) of a DataFlash log."""
    df, said = _open(path)
    scan = _Scan()
    while True:
        try:
            with said.quiet():
                m = df.recv_match(type=["GPS", "POS", "ATT", "MNT", "CAM", "TRIG", "PARM"])
        except Exception:  # a truncated record ends a partial log
            break
        if m is None:
            break
        scan.add(m)
    notes = []
    if scan.gps_clock:
        g = np.array(scan.gps_clock)
        off = float(np.median(g[:, 1] - g[:, 0]))
    else:
        off = 0.0
        notes.append("no GPS time: times are seconds since boot")
    poses, fixed = _poses(scan, off)
    if fixed:
        notes.append(FIXED_CAMERA_NOTE)
    model = ardupilot_mount(scan.params)
    if model is not None and model.servo and not fixed:
        notes.append(f"servo mount (MNT1_TYPE 1, tilt {model.pitch_min_deg:g} to "
                     f"{model.pitch_max_deg:g} deg, roll axis "
                     f"{'yes' if model.roll_axis else 'no'}): camera = vehicle attitude x "
                     f"the clamped body-frame servo angles")
    if _cut_short(df):
        notes.append(ends_early_note(scan.last_boot_s))
    warnings = said.warnings()
    return finish(path, "dataflash", poses, _track(scan, off), notes + warnings,
                  no_capture_why="no CAM or TRIG record in the log", console=warnings)


def _open(path: Path):
    from pymavlink import DFReader
    if Path(path).read_bytes()[:3] != FMT_HEAD:
        raise InputFileError(f"{path}: not an ArduPilot DataFlash log (it does not start "
                             f"with the A3 95 FMT record)")
    said = Captured("DFReader")
    try:
        with said.quiet():
            df = DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as exc:  # DFReader raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot read as an ArduPilot DataFlash log "
                             f"({exc})") from None
    return df, said


def _cut_short(df) -> bool:
    """Whether DFReader stopped at a record header whose body runs past the file's end."""
    o, data = df.offset, df.data_map
    if o < 3 or data[o - 3] != 0xA3 or data[o - 2] != 0x95:
        return False
    fmt = df.formats.get(data[o - 1])
    return fmt is not None and o - 3 + fmt.len > df.data_len


def _mount_for(scan: _Scan, t_cam: float | None, after_k: int):
    """The photo's MNT row (t, pitch, yaw_e, roll, yaw_b): the MNT with the CAM's timestamp logged right
    after it (ArduPilot's order), else one of that instant before it, else the nearest
    within a second; None without any."""
    if not scan.mnt or t_cam is None:
        return None
    mt = np.array([x[0] for x in scan.mnt])
    same = np.flatnonzero(np.abs(mt - t_cam) < SAME_INSTANT_S)
    later = same[same >= after_k]
    if len(later) or len(same):
        k = int(later[0]) if len(later) else int(same[-1])
    else:
        k = int(np.argmin(np.abs(mt - t_cam)))
        if abs(mt[k] - t_cam) > MOUNT_WINDOW_S:
            return None
    return scan.mnt[k]


def _poses(scan: _Scan, off: float) -> tuple[list[ExecutedPose], bool]:
    """One pose per CAM/TRIG; and whether any had no mount (fixed camera assumed)."""
    poses, fixed, count = [], False, {"CAM": 0, "TRIG": 0}
    # With a feedback pin ArduPilot logs TRIG at the trigger and CAM at the flash of the
    # same shutter: then CAM, the moment of exposure, is the photo.
    has_cam = any(typ == "CAM" for typ, *_ in scan.cams)
    model = ardupilot_mount(scan.params)
    for typ, m, t_boot, after_k in scan.cams:
        if has_cam and typ == "TRIG":
            continue
        count[typ] += 1
        week = _field(m, "GPSWeek", default=0)
        t = gps_to_unix_s(week, m.GPSTime) if week > 0 else \
            (t_boot + off if t_boot is not None else None)
        r, p, y = (_field(m, "R", "Roll"), _field(m, "P", "Pitch"), _field(m, "Y", "Yaw"))
        mount = _mount_for(scan, t_boot, after_k)
        if mount is None:
            fixed = True
            az, el, roll = camera_attitude_deg(r, p, y)
        elif model is not None and model.servo:
            cam = servo_camera(model, (r, p, y), (mount[3], mount[1], mount[4]))
            az, el, roll = cam.azimuth_deg, cam.elevation_deg, cam.roll_deg
        else:
            az, el, roll = camera_attitude_deg(r, p, y, mount[1], mount[2],
                                               gimbal_yaw_earth=True)
        img = int(_field(m, "Img", default=count[typ]))
        rel = _field(m, "RelAlt")
        poses.append(ExecutedPose(t, float(m.Lat), float(m.Lng), float(m.Alt),
                                  None if rel is None else float(rel), az, el, roll,
                                  f"dataflash {typ}" + (" + MNT" if mount else
                                                        " (fixed camera)"),
                                  f"image {img - 1}"))
    return poses, fixed


def _track(scan: _Scan, off: float):
    pos = scan.pos or scan.gps_pos
    if not pos:
        return None
    p = np.array(pos, float)
    a = np.array(scan.att, float) if scan.att else np.zeros((0, 4))
    mn = np.array(scan.mnt, float) if scan.mnt else None
    g = (mn[:, 0] + off, mn[:, 1], mn[:, 2]) if mn is not None else (None,) * 3
    return make_track(p[:, 0] + off, p[:, 1], p[:, 2], p[:, 3], p[:, 4], a[:, 0] + off,
                      a[:, 1], a[:, 2], a[:, 3], *g, earth=True)
