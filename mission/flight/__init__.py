"""The flight: the fly loop, the flight recorder, MQTT telemetry and the Rerun log."""
