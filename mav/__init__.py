"""MAVLink, by side of the link: missions and their files (`missions`), the ground-station client
(`gcs`) and the vehicle side (`vehicle`), over shared links, wire conversions and signing."""
