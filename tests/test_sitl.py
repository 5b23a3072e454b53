"""The built-in SITL over real UDP: MAVSDK as PX4, pymavlink as ArduPilot, faults."""

from __future__ import annotations

import asyncio
import gc
import math
import time

import pytest

from mission import encode
from sitl import Faults
from tests.gcs import download_raw, upload_raw
from tests.helpers import HOME_ALT, pymavlink_gcs, small_mission, start_vehicle, wait_for

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def angle_err(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


async def _mavsdk_connect(port: int):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(f"udpin://0.0.0.0:{port}")
    system = await m.first_autopilot(timeout_s=10)
    assert system is not None, "MAVSDK found no autopilot"
    return m, system


def test_mavsdk_flies_a_mission_like_px4():
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.camera import CameraAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync

    mission, views, frame = small_mission("px4", n=4)
    sortie = mission.sorties[0]
    plan = encode.mavsdk_mission_plan(mission, sortie)
    v = start_vehicle(speedup=10.0)

    async def fly():
        m, system = await _mavsdk_connect(v.cfg.api_port)
        mis, act, cam = MissionAsync(system), ActionAsync(system), CameraAsync(system)
        try:
            return await _fly(mis, act, cam)
        finally:
            # MAVSDK aborts if the Mavsdk instance dies before what it handed out.
            del mis, act, cam, system
            gc.collect()
            del m

    async def _fly(mis, act, cam):
        await mis.set_return_to_launch_after_mission(True)
        await asyncio.wait_for(mis.upload_mission(plan), 20)
        down = await asyncio.wait_for(mis.download_mission(), 20)
        assert len(down.mission_items) == len(plan.mission_items)
        for k, (a, b) in enumerate(zip(plan.mission_items, down.mission_items)):
            assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-7)
            assert a.longitude_deg == pytest.approx(b.longitude_deg, abs=1e-7)
            assert a.relative_altitude_m == pytest.approx(b.relative_altitude_m, abs=1e-3)
            assert a.gimbal_pitch_deg == pytest.approx(b.gimbal_pitch_deg)
            if k > 0:  # NAV_TAKEOFF carries no yaw back
                assert a.yaw_deg == pytest.approx(b.yaw_deg, abs=1e-3)
            assert a.camera_action == b.camera_action
        captures = []

        async def grab():
            async for c in cam.subscribe_capture_info():
                captures.append(c)
        task = asyncio.create_task(grab())
        await act.arm()
        await mis.start_mission()
        async for p in mis.subscribe_mission_progress():
            if p.total and p.current == p.total:
                break
        await asyncio.sleep(0.5)
        task.cancel()
        return captures

    try:
        captures = asyncio.run(asyncio.wait_for(fly(), 90))
    finally:
        v.stop()
    assert [c.index for c in captures] == list(range(4))
    for c, w in zip(captures, sortie.waypoints):
        e, n = frame.lonlat2enu(c.position.longitude_deg, c.position.latitude_deg)
        err = math.hypot(float(e) - w.east_m, float(n) - w.north_m)
        assert err < 3.0, f"photo {w.photo}: {err:.2f} m from its waypoint"
        assert c.position.absolute_altitude_m == pytest.approx(w.alt_amsl_m, abs=1.5)
        assert c.attitude_euler_angle.pitch_deg == pytest.approx(w.gimbal_pitch_deg, abs=1.0)
        assert angle_err(c.attitude_euler_angle.yaw_deg, w.yaw_deg) < 2.0
    assert not v.errors


def _autopilot_heartbeat(conn, timeout_s: float = 5.0):
    """The next HEARTBEAT of the autopilot itself (the camera and gimbal send theirs)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if hb is not None and hb.get_srcComponent() == 1:
            return hb
    return None


def test_pymavlink_flies_a_mission_like_arducopter():
    from pymavlink import mavutil
    M = mavutil.mavlink
    mission, views, frame = small_mission("ardupilot", n=3)
    sortie = mission.sorties[0]
    items = encode.ardupilot_items(mission, sortie)
    v = start_vehicle(autopilot="ardupilot", speedup=10.0)
    try:
        conn = pymavlink_gcs(v.cfg.gcs_port)
        hb = _autopilot_heartbeat(conn)
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
        assert upload_raw(conn, items) == M.MAV_MISSION_ACCEPTED
        down = download_raw(conn)
        assert len(down) == len(items)
        assert down[0].frame == 0 and down[0].z == pytest.approx(HOME_ALT)  # home is item 0
        for a, b in zip(items[1:], down[1:]):
            # ArduPilot gives DO items back in the GLOBAL frame (as the real one did)
            stored = M.MAV_FRAME_GLOBAL if a.frame == M.MAV_FRAME_MISSION else a.frame
            assert (a.command, stored) == (b.command, b.frame)
            assert b.x == int(round(a.x * encode.xy_scale(a.frame)))
            assert b.z == pytest.approx(a.z, abs=1e-3)
            assert [b.param1, b.param2, b.param3, b.param4] == pytest.approx(a.params[:4])
        # ArduCopter's default flow: arm in GUIDED, take off, then AUTO (it refuses to arm
        # in AUTO unless AUTO_OPTIONS bit 0 is set).
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
        assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5).result == 0
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        texts = []
        while True:  # ArduPilot says why before it answers
            msg = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=5)
            if msg.get_type() == "COMMAND_ACK":
                break
            texts.append(msg.text)
        assert msg.result == M.MAV_RESULT_FAILED
        assert "Arm: AUTO mode not armable" in texts
        for cmd, params in ((M.MAV_CMD_DO_SET_MODE, (1, 4)),
                            (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                            (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10))):
            p = list(params) + [0] * (7 - len(params))
            conn.mav.command_long_send(1, 1, cmd, 0, *p)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5,
                                  condition=f"COMMAND_ACK.command=={cmd}")
            assert ack.result == M.MAV_RESULT_ACCEPTED, (cmd, ack)
        wait_for(lambda: v.pos_enu_m[2] > 9.0, 20, "take-off")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
        feedback, reached, mounts, last_mount = [], set(), [], None
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and len(feedback) < 3:
            msg = conn.recv_match(type=["CAMERA_FEEDBACK", "MISSION_ITEM_REACHED",
                                        "GIMBAL_DEVICE_ATTITUDE_STATUS"], blocking=True,
                                  timeout=5)
            if msg is None:
                continue
            if msg.get_type() == "CAMERA_FEEDBACK":
                feedback.append(msg)
                mounts.append(last_mount)
            elif msg.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                last_mount = msg
            else:
                reached.add(msg.seq)
    finally:
        v.stop()
    assert [f.img_idx for f in feedback] == [1, 2, 3]
    photo_wps = [w for w in sortie.waypoints if w.photo >= 0]
    for f, mount, w in zip(feedback, mounts, photo_wps):
        e, n = frame.lonlat2enu(f.lng / 1e7, f.lat / 1e7)
        assert math.hypot(float(e) - w.east_m, float(n) - w.north_m) < 3.0
        assert f.alt_msl == pytest.approx(w.alt_amsl_m, abs=1.5)
        # CAMERA_FEEDBACK carries the vehicle's attitude (AP_Camera_Backend), the mount's
        # comes with GIMBAL_DEVICE_ATTITUDE_STATUS: a servo mount's body-frame demand,
        # the target less the vehicle's pitch (AP_Mount_Servo); it does not yaw.
        assert abs(f.pitch) < 10.0 and abs(f.roll) < 10.0  # a hovering copter's tilt
        qw, qx, qy, qz = mount.q
        pitch = math.degrees(math.asin(2 * (qw * qy - qz * qx)))
        assert pitch + f.pitch == pytest.approx(w.gimbal_pitch_deg, abs=1.0)
        assert angle_err(f.yaw, w.yaw_deg) < 2.0
    nav_seqs = [it.seq for it in items if it.command == encode.NAV_WAYPOINT and it.seq > 0]
    assert set(nav_seqs[:2]) <= reached


def test_mavsdk_finds_the_camera_and_the_gimbal():
    """The camera and gimbal are MAVLink components MAVSDK discovers (has_camera and
    has_gimbal true), whatever the autopilot."""
    from mavsdk.asyncio.plugins.camera import CameraAsync
    from mavsdk.asyncio.plugins.gimbal import GimbalAsync
    v = start_vehicle(autopilot="ardupilot")

    async def lists():
        m, system = await _mavsdk_connect(v.cfg.api_port)
        cam, gim = CameraAsync(system), GimbalAsync(system)
        try:
            async def first(gen, pred):
                async for x in gen:
                    if pred(x):
                        return x
            cams = await asyncio.wait_for(first(cam.subscribe_camera_list(),
                                                lambda c: len(c.cameras) > 0), 20)
            gims = await asyncio.wait_for(first(gim.subscribe_gimbal_list(),
                                                lambda g: len(g.gimbals) > 0), 20)
            return cams, gims
        finally:
            del cam, gim, system
            gc.collect()
            del m
    try:
        cams, gims = asyncio.run(asyncio.wait_for(lists(), 50))
    finally:
        v.stop()
    assert [c.component_id for c in cams.cameras] == [100]
    assert gims.gimbals and gims.gimbals[0].gimbal_id >= 0


def test_rejected_upload_is_reported_to_mavsdk():
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.plugins.mission import MissionError
    mission, _, _ = small_mission("px4", n=2)
    plan = encode.mavsdk_mission_plan(mission, mission.sorties[0])
    v = start_vehicle(faults=Faults(reject_mission_upload=True))

    async def go():
        m, system = await _mavsdk_connect(v.cfg.api_port)
        mis = MissionAsync(system)
        try:
            with pytest.raises(MissionError):
                await asyncio.wait_for(mis.upload_mission(plan), 20)
        finally:
            del mis, system
            gc.collect()
            del m
    try:
        asyncio.run(asyncio.wait_for(go(), 40))
    finally:
        v.stop()


def test_upload_survives_packet_loss_and_latency():
    mission, _, _ = small_mission("ardupilot", n=4)
    items = encode.ardupilot_items(mission, mission.sorties[0])
    from pymavlink import mavutil
    v = start_vehicle(autopilot="ardupilot", faults=Faults(packet_loss=0.15, latency_s=0.05))
    try:
        conn = pymavlink_gcs(v.cfg.gcs_port)
        result = None
        for _ in range(5):  # a lost MISSION_COUNT or ACK: the ground station tries again
            result = upload_raw(conn, items)
            if result is not None:
                break
        assert result == mavutil.mavlink.MAV_MISSION_ACCEPTED
        wait_for(lambda: len(v.missions[0]) == len(items), 5, "the stored mission")
    finally:
        v.stop()
    assert [it["command"] for it in v.missions[0]][1:] == [it.command for it in items][1:]


def test_low_battery_returns_to_launch():
    from pymavlink import mavutil
    M = mavutil.mavlink
    v = start_vehicle(faults=Faults(battery_start_percent=16.0), battery_minutes=0.5)
    try:
        conn = pymavlink_gcs(v.cfg.gcs_port)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        # PX4's NAV_TAKEOFF altitude is AMSL
        conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0,
                                   HOME_ALT + 10)
        text = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=20,
                               condition="'battery' in STATUSTEXT.text.lower()")
        assert text is not None and "returning" in text.text.lower()
        wait_for(lambda: v.mode == "AUTO.RTL" or v.landed, 10, "RTL")
        hb = _autopilot_heartbeat(conn)
        assert (hb.custom_mode >> 24) & 0xFF in (5, 3)  # AUTO.RTL (or loiter after landing)
    finally:
        v.stop()


def test_link_drop_and_gps_glitch_are_visible():
    v = start_vehicle(speedup=2.0, faults=Faults(link_drop_at_s=12.0, gps_glitch_at_s=4.0,
                                                 gps_glitch_m=40.0, gps_glitch_for_s=4.0))
    try:
        conn = pymavlink_gcs(v.cfg.gcs_port)
        jumps = []
        last = None
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0 and not (jumps and max(jumps) > 20.0):
            msg = conn.recv_match(type="GPS_RAW_INT", blocking=True, timeout=1)
            if msg is not None:
                if last is not None:
                    jumps.append(abs(msg.lon - last.lon) * 1e-7 * 111_320 * 0.76)
                last = msg
        assert jumps and max(jumps) > 20.0, f"GPS glitch not seen: {jumps}"
        wait_for(lambda: v.t_s > 12.5, 10, "link drop time")
        time.sleep(0.3)
        while conn.recv_match(blocking=False) is not None:
            pass
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.5) is None
    finally:
        v.stop()


def test_mavproxy_lists_the_uploaded_mission(tmp_path):
    """MAVProxy (an independent ground station) downloads what was uploaded."""
    import os
    import pty
    import select
    import shutil
    import subprocess
    exe = shutil.which("mavproxy.py")
    if exe is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    mission, _, _ = small_mission("ardupilot", n=3)
    items = encode.ardupilot_items(mission, mission.sorties[0])
    v = start_vehicle(autopilot="ardupilot")
    saved = tmp_path / "saved.waypoints"
    try:
        conn = pymavlink_gcs(v.cfg.api_port)
        assert upload_raw(conn, items) == 0
        conn.close()
        master, slave = pty.openpty()  # MAVProxy reads commands from a terminal
        proc = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{v.cfg.gcs_port}",
                                 f"--state-basedir={tmp_path}"], stdin=slave, stdout=slave,
                                stderr=slave, close_fds=True)
        os.close(slave)
        out = b""

        def pump(seconds, until=None):
            nonlocal out
            end = time.monotonic() + seconds
            while time.monotonic() < end and not (until and until in out):
                if select.select([master], [], [], 0.1)[0]:
                    try:
                        out += os.read(master, 65536)
                    except OSError:
                        return
        pump(15, b"online system 1")
        os.write(master, f"wp save {saved}\r\n".encode())
        pump(15, b"Saved")
        proc.kill()  # MAVProxy ignores SIGTERM while its console thread waits
        proc.wait(timeout=10)
        os.close(master)
    finally:
        v.stop()
    assert saved.exists(), out.decode(errors="replace")[-2000:]
    from pymavlink import mavwp
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(saved)) == len(items)
    for it in items[1:]:
        wp = loader.wp(it.seq)
        assert wp.command == it.command and wp.x == pytest.approx(it.x, abs=1e-6)


def _rate_hz(conn, msg_type: str, seconds: float) -> float:
    """Messages of ``msg_type`` a wall second, counted for ``seconds``."""
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_type() == msg_type:
            n += 1
    return n / seconds


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_set_message_interval_changes_what_is_streamed(autopilot):
    """SET_MESSAGE_INTERVAL as the real autopilots take it: a rate, -1 stops, 0 the
    default again, a message not streamed is FAILED, GET_MESSAGE_INTERVAL answers."""
    from pymavlink import mavutil
    M = mavutil.mavlink
    v = start_vehicle(autopilot=autopilot, speedup=1.0)
    try:
        conn = pymavlink_gcs(v.cfg.gcs_port)
        _autopilot_heartbeat(conn)

        def interval(msg_id, us):
            conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, us,
                                       0, 0, 0, 0, 0)
            end = time.monotonic() + 3.0
            while time.monotonic() < end:  # (GET_MESSAGE_INTERVAL's ACK may come first)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
                if ack is not None and ack.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    return ack.result
            raise AssertionError("no COMMAND_ACK for SET_MESSAGE_INTERVAL")

        att = M.MAVLINK_MSG_ID_ATTITUDE
        assert 7.0 <= _rate_hz(conn, "ATTITUDE", 2.0) <= 12.0  # 10 Hz by default
        assert interval(att, 500_000) == M.MAV_RESULT_ACCEPTED
        assert 1.0 <= _rate_hz(conn, "ATTITUDE", 3.0) <= 3.0
        conn.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, att,
                                   0, 0, 0, 0, 0, 0)
        got = conn.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=3)
        assert got is not None and (got.message_id, got.interval_us) == (att, 500_000)
        assert interval(att, -1) == M.MAV_RESULT_ACCEPTED
        assert _rate_hz(conn, "ATTITUDE", 1.5) == 0.0
        assert 4.0 <= _rate_hz(conn, "GLOBAL_POSITION_INT", 1.0)  # the others go on
        assert interval(att, 0) == M.MAV_RESULT_ACCEPTED
        assert 7.0 <= _rate_hz(conn, "ATTITUDE", 2.0) <= 12.0
        # a message this vehicle does not stream (MOUNT_STATUS) is refused, not faked
        assert interval(M.MAVLINK_MSG_ID_MOUNT_STATUS, 100_000) == M.MAV_RESULT_FAILED
    finally:
        v.stop()
