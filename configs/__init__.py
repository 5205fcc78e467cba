"""Scenario files and aircraft models shipped with rendezvous (package data, read with
importlib.resources)."""
