"""Telemetry over MQTT (aiomqtt), best effort: a broker that is down or goes away costs a
warning in the event log, never the flight.

Topics, under ``{topic_prefix}/{site}/{vehicle_id}/{flight_id}/`` (JSON payloads, UTF-8), so
that one broker serves a fleet: a subscriber to ``fly-plan/+/+/+/capture`` sees every photo of
every vehicle over every site; ``{flight_id}`` is the UTC start of the flight
(``20261215T053000Z``) and ``{vehicle_id}`` the vehicle's name (default ``sys<MAVLink system id>``):

| topic | what | rate |
| --- | --- | --- |
| ``pose`` | a track record (lat/lon, altitudes, ENU, attitude, speed) | 5 Hz |
| ``progress`` | sortie, mission item, photos, battery, phase | on change |
| ``capture`` | a captures.jsonl record | per photo |
| ``event`` | an events.jsonl record | as they happen |
| ``status`` | ``{"online": true|false}``, retained; the broker publishes ``false`` (the last will) when the link to fly-plan dies | on connect / end |

Secured brokers: ``mqtts://`` (TLS, port 8883 by default) with the broker's CA certificate
(``ca_file``; the system's trust store without one) and optionally a client certificate and key;
``user:password@`` in the URL or ``username`` / ``password`` in the site file. A broker that
refuses the credentials or the certificate is an error before the flight
(:func:`check_broker`); a broker that is down or goes away later costs a warning only.
"""

from __future__ import annotations

import asyncio
import json
import queue
import ssl
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from urllib.parse import unquote, urlparse

from mission.errors import ConfigError


@dataclass(frozen=True)
class MqttConfig:
    host: str
    port: int = 1883
    topic_prefix: str = "fly-plan"
    username: str | None = None
    password: str | None = None
    tls: bool = False
    ca_file: str | None = None      # PEM CA certificate(s) the broker's certificate must chain to
    cert_file: str | None = None    # PEM client certificate (brokers that require one)
    key_file: str | None = None     # its private key
    vehicle_id: str | None = None   # topic level; default sys<MAVLink system id>

    def with_files(self, ca_file: str | None = None, cert_file: str | None = None,
                   key_file: str | None = None) -> "MqttConfig":
        """This config with the given TLS files (each checked readable), TLS switched on."""
        for flag, path in (("--mqtt-ca", ca_file), ("--mqtt-cert", cert_file),
                           ("--mqtt-key", key_file)):
            if path is not None and not Path(path).is_file():
                raise ConfigError(f"{flag} {path}: no such file")
        if (cert_file is None) != (key_file is None):
            raise ConfigError("--mqtt-cert and --mqtt-key: give both or neither")
        if ca_file is None and cert_file is None:
            return self
        return replace(self, tls=True, ca_file=ca_file or self.ca_file,
                       cert_file=cert_file or self.cert_file, key_file=key_file or self.key_file)

    def tls_context(self) -> ssl.SSLContext | None:
        """The TLS context (server certificate verified against ``ca_file`` or the system)."""
        if not self.tls:
            return None
        try:
            ctx = ssl.create_default_context(cafile=self.ca_file)
            if self.cert_file:
                ctx.load_cert_chain(self.cert_file, self.key_file)
        except (OSError, ssl.SSLError) as exc:
            raise ConfigError(f"MQTT TLS files (ca {self.ca_file}, cert {self.cert_file}): "
                              f"cannot be loaded ({exc.__class__.__name__}: {exc})") from None
        return ctx


def mqtt_from_url(url: str) -> MqttConfig:
    """``mqtt://[user:pass@]host[:port][/prefix]`` (``mqtts://`` for TLS, port 8883)."""
    u = urlparse(url)
    try:
        port = u.port
    except ValueError:
        port = -1
    if u.scheme not in ("mqtt", "mqtts") or not u.hostname or port == -1:
        raise ConfigError(f"--mqtt {url!r}: use mqtt://[user:password@]host[:port][/prefix] "
                          "(or mqtts:// for TLS)")
    prefix = u.path.strip("/") or "fly-plan"
    user = unquote(u.username) if u.username else None
    password = unquote(u.password) if u.password else None
    return MqttConfig(u.hostname, port or (8883 if u.scheme == "mqtts" else 1883), prefix,
                      user, password, u.scheme == "mqtts")


# CONNACK codes that retrying cannot mend (MQTT 3.1.1 4, 5; MQTT 5 0x86, 0x87, 0x8C).
_REFUSED = {4: "bad user name or password", 5: "not authorised",
            134: "bad user name or password", 135: "not authorised",
            140: "bad authentication method"}


def _client(cfg: MqttConfig, will_topic: str | None = None):
    import aiomqtt
    will = (aiomqtt.Will(will_topic, json.dumps({"online": False}), qos=1, retain=True)
            if will_topic else None)
    return aiomqtt.Client(cfg.host, cfg.port, username=cfg.username, password=cfg.password,
                          tls_context=cfg.tls_context(), will=will, timeout=3)


def _refusal(cfg: MqttConfig, exc: BaseException) -> str | None:
    """One line when ``exc`` says the broker refused us for good, else None."""
    import aiomqtt
    where = f"MQTT broker {cfg.host}:{cfg.port}"
    rc = getattr(exc, "rc", None)
    code = getattr(rc, "value", rc)
    if isinstance(exc, aiomqtt.MqttCodeError) and code in _REFUSED:
        who = f"user {cfg.username!r}" if cfg.username else "an anonymous client"
        return f"{where} refused {who}: {_REFUSED[code]} (CONNACK {code})"
    cause = exc.__cause__ or exc.__context__ or exc
    if isinstance(cause, ssl.SSLCertVerificationError) or isinstance(exc, ssl.SSLError):
        return (f"{where}: TLS certificate not accepted ({getattr(cause, 'verify_message', '')}"
                f" {cause.__class__.__name__}); give the broker's CA with --mqtt-ca").replace(
                    "( ", "(")
    return None


def check_broker(cfg: MqttConfig, timeout_s: float = 5.0) -> None:
    """Connect once and disconnect; raise :class:`ConfigError` (one line) when the broker
    refuses the credentials or the certificate. A broker that cannot be reached only warns
    later (telemetry is best effort), so that is not an error here."""
    async def once() -> None:
        async with _client(cfg):
            pass

    try:
        asyncio.run(asyncio.wait_for(once(), timeout_s))
    except ConfigError:
        raise
    except Exception as exc:  # classify: refused for good is an error, the rest best effort
        line = _refusal(cfg, exc)
        if line is not None:
            raise ConfigError(line) from None


class MqttPublisher:
    """Publishes in its own thread and event loop; :meth:`put` never blocks or raises."""

    def __init__(self, cfg: MqttConfig, site: str, warn=lambda text: None,
                 vehicle_id: str = "sys1", flight_id: str | None = None):
        self.cfg, self.site, self.warn = cfg, site, warn
        flight_id = flight_id or time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self.base_topic = (f"{cfg.topic_prefix}/{site}/{cfg.vehicle_id or vehicle_id}/"
                           f"{flight_id}")
        self.refused: str | None = None
        self._q: queue.Queue = queue.Queue(maxsize=10000)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fly-plan-mqtt", daemon=True)
        self.sent = 0
        self.connected = False

    def start(self) -> "MqttPublisher":
        self._thread.start()
        return self

    def put(self, kind: str, payload: dict) -> None:
        try:
            self._q.put_nowait((kind, json.dumps(payload)))
        except queue.Full:
            pass

    def listener(self, kind: str, rec: dict) -> None:
        """A :class:`mission.flight.record.FlightRecord` listener."""
        topic = {"track": "pose", "captures": "capture", "events": "event"}.get(kind)
        if topic and not (kind == "events" and rec.get("kind") == "mqtt"):
            self.put(topic, rec)

    def stop(self, drain_s: float = 2.0) -> None:
        end = time.monotonic() + drain_s
        while not self._q.empty() and self.connected and time.monotonic() < end:
            time.sleep(0.05)
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        # aiomqtt leaves a failed future behind when the broker vanishes; it is handled here.
        asyncio.get_running_loop().set_exception_handler(lambda loop, ctx: None)
        warned = False
        status = f"{self.base_topic}/status"
        while not self._stop.is_set():
            try:
                async with _client(self.cfg, will_topic=status) as client:
                    self.connected = True
                    await client.publish(status, json.dumps({"online": True}), qos=1,
                                         retain=True)
                    if warned:
                        self.warn(f"MQTT broker {self.cfg.host}:{self.cfg.port} is back")
                    warned = False
                    while not self._stop.is_set():
                        try:
                            kind, payload = self._q.get(timeout=0.1)
                        except queue.Empty:
                            await asyncio.sleep(0)
                            continue
                        await client.publish(f"{self.base_topic}/{kind}", payload, qos=0)
                        self.sent += 1
                    await client.publish(status, json.dumps({"online": False}), qos=1,
                                         retain=True)
            except Exception as exc:  # any broker trouble: warn once, retry
                self.connected = False
                refused = _refusal(self.cfg, exc)
                if refused is not None:  # retrying cannot mend it: say so once and stop
                    self.refused = refused
                    self.warn(refused + "; telemetry continues locally")
                    return
                if not warned:
                    warned = True
                    self.warn(f"MQTT broker {self.cfg.host}:{self.cfg.port} unavailable "
                              f"({exc.__class__.__name__}); telemetry continues locally")
                for _ in range(20):
                    if self._stop.is_set():
                        break
                    await asyncio.sleep(0.1)
