"""MAVLink side: geodesy, timed missions from plans, export files, and mission upload/download
to autopilots (pymavlink and MAVSDK backends)."""
