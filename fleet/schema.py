"""The fleet database's schema (PostgreSQL, schema ``fleet``): versioned migrations and the indexes reviews need.

Applied by the shipper (the role that owns the tables) under an advisory lock, so fifty robots starting at
once migrate it once; each applied version is a row of ``fleet.schema_version``. The review service never
migrates: it checks the version and refuses a database newer than the build. Reviewing needs a role apart
that can only read (e.g. ``GRANT pg_read_all_data TO fleet_review``); the service refuses a role that can write.
"""
from __future__ import annotations

SCHEMA_VERSION = 1
_LOCK = 0x0DEE95A7  # pg_advisory_xact_lock key: one migrating shipper at a time

#: version -> statements that bring the database from version-1 to version.
MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        """CREATE TABLE fleet.robots (
            name text PRIMARY KEY,
            log_created_s double precision,      -- the robot's event log (its schema v1 stamp): one log per name
            shipped_through bigint NOT NULL DEFAULT 0,  -- every local id up to this one is here (or never will be)
            first_seen_s double precision NOT NULL,
            last_seen_s double precision NOT NULL,
            backlog integer NOT NULL DEFAULT 0)""",
        """CREATE TABLE fleet.events (
            id bigserial PRIMARY KEY,
            robot text NOT NULL REFERENCES fleet.robots(name),
            local_id bigint NOT NULL,
            kind text NOT NULL,
            start_s double precision NOT NULL,
            end_s double precision,
            open boolean NOT NULL DEFAULT false,
            horizon_s double precision,
            track_id bigint,
            class_name text,
            alive boolean,
            predicted_distance_m double precision,
            actual_distance_m double precision,
            robot_speed_mps double precision,
            object_speed_mps double precision,
            object_heading_rad double precision,
            decision text,
            state text,
            reason text,
            recording text,                      -- the object's key in the recordings store
            recording_status text,               -- stored | none | skipped: ... | missing: ...
            recording_bytes bigint,
            snapshot jsonb,
            detail jsonb,
            shipped_s double precision NOT NULL,
            UNIQUE (robot, local_id))""",
        # a shift's list for one robot: (robot, start_s); the fleet's list in a window: start_s
        "CREATE INDEX events_robot_start ON fleet.events (robot, start_s)",
        "CREATE INDEX events_start ON fleet.events (start_s)",
        # Table II: the collision rows only, with what it aggregates, so it is an index-only scan
        """CREATE INDEX events_collision_summary ON fleet.events (start_s)
            INCLUDE (robot, horizon_s, predicted_distance_m, actual_distance_m, robot_speed_mps, object_speed_mps)
            WHERE kind = 'collision' AND horizon_s IS NOT NULL""",
    ),
}


def migrate(conn) -> int:
    """Bring the database to SCHEMA_VERSION in one transaction; return the version it had. Refuses a newer one."""
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (_LOCK,))
        conn.execute("CREATE SCHEMA IF NOT EXISTS fleet")
        conn.execute("CREATE TABLE IF NOT EXISTS fleet.schema_version (version integer PRIMARY KEY, "
                     "applied_at timestamptz NOT NULL DEFAULT now())")
        have = conn.execute("SELECT coalesce(max(version), 0) FROM fleet.schema_version").fetchone()[0]
        if have > SCHEMA_VERSION:
            raise RuntimeError(f"fleet database schema v{have} is newer than this build (v{SCHEMA_VERSION}); upgrade")
        for v in range(have + 1, SCHEMA_VERSION + 1):
            for stmt in MIGRATIONS[v]:
                conn.execute(stmt)
            conn.execute("INSERT INTO fleet.schema_version (version) VALUES (%s)", (v,))
    return have


def check(conn) -> int:
    """The database's version for a reader: RuntimeError when there is no fleet schema or it is newer."""
    row = conn.execute("SELECT to_regclass('fleet.schema_version') IS NOT NULL").fetchone()
    if not row[0]:
        raise RuntimeError("no fleet schema in this database yet (a robot's first `events ship` creates it)")
    have = conn.execute("SELECT coalesce(max(version), 0) FROM fleet.schema_version").fetchone()[0]
    if have > SCHEMA_VERSION:
        raise RuntimeError(f"fleet database schema v{have} is newer than this build (v{SCHEMA_VERSION}); upgrade")
    return have


def can_write(conn) -> bool:
    """Whether the connected role may change the fleet's rows (the review service's role must not)."""
    row = conn.execute("SELECT has_table_privilege(current_user, 'fleet.events', 'INSERT') "
                       "OR has_table_privilege(current_user, 'fleet.events', 'UPDATE') "
                       "OR has_table_privilege(current_user, 'fleet.events', 'DELETE')").fetchone()
    return bool(row[0])
