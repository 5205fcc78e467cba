"""rendezvous: formation rendezvous planning for fixed-wing UAVs."""
