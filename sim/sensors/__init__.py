"""What the supervisor sees of the world: a token-level sensor, and a rendered RGB-D camera + real detector."""
