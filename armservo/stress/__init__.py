"""Stress tests of armservo's public entry points: randomized bad and good inputs."""
