"""The composition root: the `deepspatial` command and the wiring of the program (nothing imports it)."""
