"""The MAVLink services the vehicle serves: the mission protocol and parameters.

Mission upload follows each autopilot's own implementation: the vehicle asks for item
after item, asks again when an item does not come (PX4 after 0.25 s, ArduPilot after
1 s of its own time — ``MissionItemProtocol::update``), gives up with
OPERATION_CANCELLED when the ground station stays silent; an item of the wrong sequence
number is ignored by PX4 when it is the one just received (a duplicate) and answered
with MAV_MISSION_INVALID_SEQUENCE by ArduPilot without ending the upload (and one that
comes after the upload with MAV_MISSION_ERROR); an item the
vehicle cannot fly ends the upload: an unknown command with MAV_MISSION_UNSUPPORTED, a
position in a local frame with MAV_MISSION_UNSUPPORTED_FRAME. Times are simulated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.geo import POSITION_FRAMES_XY, xy_scale
from sitl.personality import MISSION_COMMANDS

MAX_ITEMS = 1000
POSITION_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF,
                               M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM})


@dataclass
class Upload:
    """A mission upload in progress on one link."""

    count: int
    mtype: int
    peer: tuple[int, int]
    items: list = field(default_factory=list)
    seq: int = 0
    last_request_s: float = 0.0
    last_item_s: float = 0.0


@dataclass(frozen=True)
class Timing:
    retry_s: float       # ask again for an item that did not come
    timeout_s: float     # give the upload up


PX4_TIMING = Timing(retry_s=0.25, timeout_s=5.0)
APM_TIMING = Timing(retry_s=1.0, timeout_s=8.0)


def item_from_msg(msg, legacy: bool) -> dict:
    scale = 1.0 if legacy else xy_scale(msg.frame)
    return dict(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                param3=msg.param3, param4=msg.param4, x=msg.x / scale, y=msg.y / scale,
                z=msg.z)


def check_item(it: dict, mtype: int) -> int:
    """MAV_MISSION_RESULT of storing one item (as both autopilots judge it)."""
    if mtype != M.MAV_MISSION_TYPE_MISSION:
        return M.MAV_MISSION_ACCEPTED
    if it["command"] not in MISSION_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED
    if it["command"] in POSITION_COMMANDS and it["frame"] not in POSITION_FRAMES_XY:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    return M.MAV_MISSION_ACCEPTED


class MissionServer:
    """Mission upload/download/clear/set-current for a vehicle (``v``: the SimVehicle)."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.timing = PX4_TIMING if vehicle.px4 else APM_TIMING

    # --- helpers ------------------------------------------------------------------
    def _ack(self, link, peer, result: int, mtype: int) -> None:
        self.v.send(link, M.MAVLink_mission_ack_message(peer[0], peer[1], result, mtype))

    def _request(self, link) -> None:
        """Ask for the next item: PX4 with MISSION_REQUEST_INT, ArduPilot with the legacy
        MISSION_REQUEST (``queued_request_send``); both take MISSION_ITEM_INT back."""
        up = link.upload
        up.last_request_s = self.v.t_s
        kind = M.MAVLink_mission_request_int_message if self.v.px4 else \
            M.MAVLink_mission_request_message
        self.v.send(link, kind(up.peer[0], up.peer[1], up.seq, up.mtype))

    # --- upload ---------------------------------------------------------------------
    def on_count(self, link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.v.cfg.faults.reject_mission_upload and mtype == 0:
            self._ack(link, peer, M.MAV_MISSION_DENIED, mtype)
            self.v.statustext(link, M.MAV_SEVERITY_WARNING, "Mission upload denied")
            return
        if msg.count > MAX_ITEMS:
            self._ack(link, peer, M.MAV_MISSION_NO_SPACE, mtype)
            return
        if msg.count == 0:
            self.v.store_mission(mtype, [])
            self._ack(link, peer, M.MAV_MISSION_ACCEPTED, mtype)
            return
        link.upload = Upload(msg.count, mtype, peer, [None] * msg.count,
                             last_item_s=self.v.t_s)
        self._request(link)

    def on_item(self, link, msg, legacy: bool = False) -> None:
        up = link.upload
        if up is None:
            if not self.v.px4:  # ArduPilot: an item outside an upload is an error
                self._ack(link, (msg.get_srcSystem(), msg.get_srcComponent()),
                          M.MAV_MISSION_ERROR, getattr(msg, "mission_type", 0))
            return
        mtype = getattr(msg, "mission_type", 0)
        if msg.seq != up.seq or mtype != up.mtype:
            if not self.v.px4:
                self._ack(link, up.peer, M.MAV_MISSION_INVALID_SEQUENCE, up.mtype)
            return  # PX4: a repeat of the item just taken is ignored
        it = item_from_msg(msg, legacy)
        result = check_item(it, mtype)
        if result != M.MAV_MISSION_ACCEPTED:
            link.upload = None
            self._ack(link, up.peer, result, mtype)
            return
        up.items[msg.seq] = it
        up.seq += 1
        up.last_item_s = self.v.t_s
        if up.seq < up.count:
            self._request(link)
            return
        link.upload = None
        self.v.upload_done(link, mtype, up.items)
        self._ack(link, up.peer, M.MAV_MISSION_ACCEPTED, mtype)

    def tick(self, link) -> None:
        """Ask again for an item that did not come; give up when the peer is silent."""
        up = link.upload
        if up is None:
            return
        if self.v.t_s - up.last_item_s > self.timing.timeout_s:
            link.upload = None
            self._ack(link, up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mtype)
        elif self.v.t_s - up.last_request_s > self.timing.retry_s:
            self._request(link)

    # --- download, clear, current ------------------------------------------------------
    def on_request_list(self, link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        self.v.send(link, M.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), len(self.v.missions[mtype]), mtype))

    def on_request(self, link, msg, legacy: bool = False) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self.v.missions[mtype]
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if not 0 <= msg.seq < len(items):
            self._ack(link, peer, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[msg.seq]
        current = 1 if msg.seq == self.v.current_seq else 0
        common = (peer[0], peer[1], it["seq"], it["frame"], it["command"], current,
                  it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"])
        if legacy:
            out = M.MAVLink_mission_item_message(*common, it["x"], it["y"], it["z"], mtype)
        else:
            k = xy_scale(it.get("xy_frame", it["frame"]))
            out = M.MAVLink_mission_item_int_message(
                *common, int(round(it["x"] * k)), int(round(it["y"] * k)), it["z"], mtype)
        self.v.send(link, out)

    def on_clear_all(self, link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        for k in (self.v.missions if mtype == M.MAV_MISSION_TYPE_ALL else [mtype]):
            self.v.store_mission(k, [])
        self._ack(link, (msg.get_srcSystem(), msg.get_srcComponent()),
                  M.MAV_MISSION_ACCEPTED, mtype)

    def on_set_current(self, link, msg) -> None:
        # Out of range: neither real autopilot says anything (golden transcripts).
        self.v.set_current(msg.seq)


class Params:
    """The parameter table (PARAM_REQUEST_LIST/READ, PARAM_SET) of a vehicle."""

    def __init__(self, vehicle, values: dict[str, float]):
        self.v = vehicle
        self.values = values

    def get(self, name: str, default: float | None = None):
        return self.values.get(name, default)

    def _send(self, link, name: str) -> None:
        names = list(self.values)
        self.v.send(link, M.MAVLink_param_value_message(
            name.encode(), float(self.values[name]), M.MAV_PARAM_TYPE_REAL32, len(names),
            names.index(name)))

    def on_request_list(self, link, msg) -> None:
        for name in self.values:
            self._send(link, name)

    def on_request_read(self, link, msg) -> None:
        names = list(self.values)
        name = msg.param_id if msg.param_index < 0 else (
            names[msg.param_index] if msg.param_index < len(names) else None)
        if name in self.values:
            self._send(link, name)

    def on_set(self, link, msg) -> None:
        self.values[msg.param_id] = float(msg.param_value)
        self._send(link, msg.param_id)
