"""Stages with their files: planning, exporting and flying end to end, writing JSON, CSV and pictures."""
