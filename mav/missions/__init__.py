"""Missions: timed MAVLink items from trajectories, their geodesy, fences, schedules and file formats."""
