"""Fleet review: robots ship their closed episodes and events to PostgreSQL and their recordings to an object
store (``fleet.shipper``); one read-only service serves them for the whole fleet (``fleet.app``).

Needs the ``fleet`` extra (psycopg 3, psycopg-pool, obstore); nothing on a robot's control path imports it.
"""
