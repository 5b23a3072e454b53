"""MQTT over TLS with a password file: a real mosquitto, certificates made by openssl here."""

from __future__ import annotations

import getpass
import json
import shutil
import socket
import ssl
import subprocess
import time

import pytest

from mission.errors import ConfigError
from mission.flight.mqtt import MqttPublisher, check_broker, mqtt_from_url

USER, PASSWORD = "pilot", "s3cret:with@odd/chars"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _openssl(*args: str, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _certificates(d):
    """A CA, and a server certificate for 127.0.0.1 / localhost signed by it."""
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
             "/CN=fly-plan test CA", "-keyout", "ca.key", "-out", "ca.crt", cwd=d)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost",
             "-keyout", "server.key", "-out", "server.csr", cwd=d)
    (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
             "-CAcreateserial", "-days", "2", "-extfile", "san.ext", "-out", "server.crt",
             cwd=d)
    # A second CA that signed nothing: a client trusting it must refuse the broker.
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
             "/CN=other CA", "-keyout", "other.key", "-out", "other.crt", cwd=d)


@pytest.fixture(scope="module")
def tls_broker(tmp_path_factory):
    exe = shutil.which("mosquitto")
    if exe is None or shutil.which("openssl") is None or shutil.which("mosquitto_passwd") is None:
        pytest.skip("mosquitto, mosquitto_passwd and openssl are needed "
                    "(apt-get install -y mosquitto openssl)")
    d = tmp_path_factory.mktemp("broker")
    _certificates(d)
    subprocess.run(["mosquitto_passwd", "-b", "-c", str(d / "passwd"), USER, PASSWORD],
                   check=True, capture_output=True)
    port = _free_port()
    (d / "mosquitto.conf").write_text(
        # mosquitto started as root drops to user "mosquitto", who cannot read our files.
        f"user {getpass.getuser()}\n"
        f"listener {port} 127.0.0.1\nallow_anonymous false\npassword_file {d / 'passwd'}\n"
        f"cafile {d / 'ca.crt'}\ncertfile {d / 'server.crt'}\nkeyfile {d / 'server.key'}\n")
    proc = subprocess.Popen([exe, "-c", str(d / "mosquitto.conf")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    for _ in range(100):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    yield d, port
    proc.kill()
    proc.wait(timeout=5)


def _url(port: int, user: str = USER, password: str = PASSWORD) -> str:
    from urllib.parse import quote
    return f"mqtts://{quote(user, safe='')}:{quote(password, safe='')}@127.0.0.1:{port}/fleet"


def _subscribe(d, port):
    import paho.mqtt.client as mqtt
    got: dict[str, list] = {}
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    c.username_pw_set(USER, PASSWORD)
    c.tls_set(ca_certs=str(d / "ca.crt"))
    c.on_message = lambda cl, u, m: got.setdefault(m.topic, []).append(json.loads(m.payload))
    c.connect("127.0.0.1", port)
    c.subscribe("fleet/#", qos=1)
    c.loop_start()
    time.sleep(0.3)
    return c, got


def test_tls_with_password_delivers_every_capture(tls_broker):
    d, port = tls_broker
    cfg = mqtt_from_url(_url(port)).with_files(ca_file=str(d / "ca.crt"))
    assert cfg.tls and cfg.port == port and cfg.password == PASSWORD
    check_broker(cfg)  # accepted: no error
    sub, got = _subscribe(d, port)
    warnings: list[str] = []
    pub = MqttPublisher(cfg, "site-a", warn=warnings.append, vehicle_id="sys1",
                        flight_id="20261215T000000Z").start()
    try:
        for i in range(25):
            pub.listener("captures", {"image_index": i})
        deadline = time.monotonic() + 10
        while pub.sent < 25 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        pub.stop()
        time.sleep(0.3)
        sub.loop_stop()
        sub.disconnect()
    assert warnings == []
    caps = got["fleet/site-a/sys1/20261215T000000Z/capture"]
    assert [c["image_index"] for c in caps] == list(range(25))
    status = got["fleet/site-a/sys1/20261215T000000Z/status"]
    assert status[0] == {"online": True} and status[-1] == {"online": False}


def test_wrong_password_is_one_line(tls_broker):
    d, port = tls_broker
    cfg = mqtt_from_url(_url(port, password="wrong")).with_files(ca_file=str(d / "ca.crt"))
    with pytest.raises(ConfigError) as e:
        check_broker(cfg)
    line = str(e.value)
    assert "\n" not in line and f"127.0.0.1:{port}" in line and USER in line
    assert "password" in line or "authorised" in line


def test_publisher_stops_retrying_when_refused(tls_broker):
    d, port = tls_broker
    cfg = mqtt_from_url(_url(port, user="nobody")).with_files(ca_file=str(d / "ca.crt"))
    warnings: list[str] = []
    pub = MqttPublisher(cfg, "site-a", warn=warnings.append).start()
    deadline = time.monotonic() + 10
    while pub.refused is None and time.monotonic() < deadline:
        time.sleep(0.05)
    pub.stop()
    assert pub.refused and len(warnings) == 1 and "nobody" in warnings[0]


def test_untrusted_certificate_is_one_line(tls_broker):
    d, port = tls_broker
    cfg = mqtt_from_url(_url(port)).with_files(ca_file=str(d / "other.crt"))
    with pytest.raises(ConfigError) as e:
        check_broker(cfg)
    assert "certificate" in str(e.value) and "\n" not in str(e.value)


def test_plain_client_cannot_talk_to_the_tls_listener(tls_broker):
    d, port = tls_broker
    cfg = mqtt_from_url(f"mqtt://{USER}:x@127.0.0.1:{port}")
    assert not cfg.tls
    # Not refused for good (the TLS listener just drops the plain connection): no error here,
    # the flight goes on and telemetry warns.
    check_broker(cfg, timeout_s=2.0)


def test_tls_file_options_are_checked(tmp_path):
    cfg = mqtt_from_url("mqtts://127.0.0.1")
    assert cfg.port == 8883
    with pytest.raises(ConfigError, match="--mqtt-ca"):
        cfg.with_files(ca_file=str(tmp_path / "none.crt"))
    (tmp_path / "c.pem").write_text("x")
    with pytest.raises(ConfigError, match="both"):
        cfg.with_files(cert_file=str(tmp_path / "c.pem"))
    with pytest.raises(ConfigError, match="cannot be loaded"):
        cfg.with_files(ca_file=str(tmp_path / "c.pem")).tls_context()
    for bad in ("http://x", "mqtt://", "mqtt://h:notaport"):
        with pytest.raises(ConfigError, match="--mqtt"):
            mqtt_from_url(bad)
    assert isinstance(ssl.create_default_context(), ssl.SSLContext)


def test_main_job_over_tls_delivers_every_capture_and_refuses_bad_credentials(tls_broker,
                                                                             tmp_path):
    from tests.helpers import fly_plan, small_demo
    d, port = tls_broker
    site = small_demo(tmp_path)
    bad = fly_plan(site, "--out", tmp_path / "bad", "--mqtt", _url(port, password="nope"),
                   "--mqtt-ca", d / "ca.crt", "--rerun", "off")
    assert bad.returncode == 2 and "refused" in bad.stderr and bad.stderr.count("\n") == 1
    assert not (tmp_path / "bad" / "flight").exists()
    sub, got = _subscribe(d, port)
    try:
        r = fly_plan(site, "--out", tmp_path / "out", "--mqtt", _url(port), "--mqtt-ca",
                     d / "ca.crt", "--rerun", "off", "--speedup", "40")
        time.sleep(0.5)
    finally:
        sub.loop_stop()
        sub.disconnect()
    assert r.returncode == 0, r.stderr[-2000:]
    caps = (tmp_path / "out" / "flight" / "captures.jsonl").read_text().splitlines()
    topics = [t for t in got if t.endswith("/capture")]
    assert len(topics) == 1 and topics[0].startswith(f"fleet/{yaml_name(site)}/")
    assert len(got[topics[0]]) == len(caps) > 0


def yaml_name(site) -> str:
    import yaml
    return yaml.safe_load(site.read_text())["name"]
