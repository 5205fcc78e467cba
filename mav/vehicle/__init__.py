"""The vehicle side of the link: a MAVLink endpoint per vehicle and its mission server."""
