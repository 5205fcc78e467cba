"""The ground-station side of the link: vehicles files, the mission protocol client, verified uploads,
MAVSDK."""
