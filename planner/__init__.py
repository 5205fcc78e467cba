"""Planning: scenarios, Dubins assignment of rendezvous points (high level) and SCP trajectories
(low level)."""
