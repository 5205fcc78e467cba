"""Helpers for tests and benchmarks: generated scenarios, a lossy UDP relay, stand-alone endpoints,
synthetic plans."""
