"""Telemetry over MQTT (aiomqtt), best effort: a broker that is down or goes away costs a
warning in the event log, never the flight.

Topics, under ``{topic_prefix}/{site}/`` (JSON payloads, UTF-8):

| topic | what | rate |
| --- | --- | --- |
| ``pose`` | a track record (lat/lon, altitudes, ENU, attitude, speed) | 5 Hz |
| ``progress`` | sortie, mission item, photos, battery, phase | on change |
| ``capture`` | a captures.jsonl record | per photo |
| ``event`` | an events.jsonl record | as they happen |
"""

from __future__ import annotations

import asyncio
import json
import queue
import threading
import time
from dataclasses import dataclass
from urllib.parse import urlparse

from mission.errors import ConfigError


@dataclass(frozen=True)
class MqttConfig:
    host: str
    port: int = 1883
    topic_prefix: str = "fly-plan"
    username: str | None = None
    password: str | None = None
    tls: bool = False


def mqtt_from_url(url: str) -> MqttConfig:
    """``mqtt://[user:pass@]host[:port][/prefix]`` (``mqtts://`` for TLS)."""
    u = urlparse(url)
    if u.scheme not in ("mqtt", "mqtts") or not u.hostname:
        raise ConfigError(f"--mqtt {url!r}: use mqtt://host:port (or mqtts:// for TLS)")
    prefix = u.path.strip("/") or "fly-plan"
    return MqttConfig(u.hostname, u.port or (8883 if u.scheme == "mqtts" else 1883), prefix,
                      u.username, u.password, u.scheme == "mqtts")


class MqttPublisher:
    """Publishes in its own thread and event loop; :meth:`put` never blocks or raises."""

    def __init__(self, cfg: MqttConfig, site: str, warn=lambda text: None):
        self.cfg, self.site, self.warn = cfg, site, warn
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
        import aiomqtt
        # aiomqtt leaves a failed future behind when the broker vanishes; it is handled here.
        asyncio.get_running_loop().set_exception_handler(lambda loop, ctx: None)
        warned = False
        while not self._stop.is_set():
            try:
                tls = aiomqtt.TLSParameters() if self.cfg.tls else None
                async with aiomqtt.Client(self.cfg.host, self.cfg.port,
                                          username=self.cfg.username,
                                          password=self.cfg.password, tls_params=tls,
                                          timeout=3) as client:
                    self.connected = True
                    if warned:
                        self.warn(f"MQTT broker {self.cfg.host}:{self.cfg.port} is back")
                    warned = False
                    while not self._stop.is_set():
                        try:
                            kind, payload = self._q.get(timeout=0.1)
                        except queue.Empty:
                            await asyncio.sleep(0)
                            continue
                        await client.publish(f"{self.cfg.topic_prefix}/{self.site}/{kind}",
                                             payload, qos=0)
                        self.sent += 1
            except Exception as exc:  # any broker trouble: warn once, retry
                self.connected = False
                if not warned:
                    warned = True
                    self.warn(f"MQTT broker {self.cfg.host}:{self.cfg.port} unavailable "
                              f"({exc.__class__.__name__}); telemetry continues locally")
                for _ in range(20):
                    if self._stop.is_set():
                        break
                    await asyncio.sleep(0.1)
