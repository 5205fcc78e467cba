"""Benchmarks (`rendezvous bench TARGET`): timings and figures against the stated targets."""
