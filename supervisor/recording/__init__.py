"""Episode recordings: a ring buffer of what the supervisor saw and did, written as MCAP around each episode."""
