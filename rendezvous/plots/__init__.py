"""Pictures (matplotlib, Agg): plans, missions, SITL tracks, flights and envelopes."""
