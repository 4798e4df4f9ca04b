"""The orienting planners: sensor-based (§5.5) and sensorless (§5.4) search."""
