"""Files (issue 28): the event log and the recordings are 0600 in 0700 folders; a recording path read from the
log is served (real HTTP) or exported (the CLI) only if it resolves under the recordings folder; an export
never writes through a symlink in its output folder. A real SupervisorService, real SQLite, real MCAP files."""
from __future__ import annotations

import os
import shutil
import sqlite3
import stat
from pathlib import Path

import pytest

from testbed.api_live import serve
from tests.unit.supervisor.recording.test_recording import _drive, _service


def _mode(p: Path) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


def _cli(*argv: str) -> int:
    from deepspatial.cli import main

    return main(list(argv))


@pytest.fixture
def recorded(tmp_path):
    """A service that recorded one episode, still running (its log writable), with the API served."""
    cfg_dir = tmp_path / "new" / "deeper"
    from supervisor.config import Config, merge
    from supervisor.build import build_service
    from tests.unit.supervisor.recording.test_recording import Clock

    cfg = merge(Config(), {"events": {"path": str(cfg_dir / "ev.sqlite")},
                           "recording": {"before_s": 2.0, "after_s": 1.0}})
    clock = Clock()
    svc = build_service(cfg, clock=clock)
    svc.start()
    try:
        _drive(svc, clock, 6.0, collide_at=(3.0,))
        clock.t += 5.0
        svc.recorder.poll()
        assert svc.recorder.flush(20.0) and svc.events.flush(10.0)
        row = svc.history.query(kind="collision", limit=10)[0]
        assert row["recording"] and Path(row["recording"]).is_file()
        yield svc, row, cfg_dir
    finally:
        svc.close()


def _point(db: Path, event_id: int, path) -> None:
    with sqlite3.connect(db) as c:
        c.execute("UPDATE events SET recording = ? WHERE id = ?", (str(path), event_id))


def test_the_log_and_the_recordings_are_0600_in_0700_folders(recorded, tmp_path):
    svc, row, folder = recorded
    assert _mode(tmp_path / "new") == 0o700 and _mode(folder) == 0o700      # the folders it made
    for p in folder.glob("ev.sqlite*"):                                      # the file, its -wal and -shm
        assert _mode(p) == 0o600, (p, oct(_mode(p)))
    rec_dir = Path(row["recording"]).parent
    assert rec_dir == svc.history.recordings_dir.resolve() and _mode(rec_dir) == 0o700
    modes = {p.name: oct(_mode(p)) for p in rec_dir.iterdir()}
    assert modes and set(modes.values()) == {"0o600"}, modes


def test_an_existing_log_file_is_made_0600(tmp_path):
    from supervisor.events.writer import EventWriter

    db = tmp_path / "ev.sqlite"
    db.touch()
    os.chmod(db, 0o644)
    os.chmod(tmp_path, 0o755)
    log = EventWriter(db)
    log.start()
    log.close()
    assert _mode(db) == 0o600
    assert _mode(tmp_path) == 0o755   # a folder that was there is the operator's: left as it was


def test_a_recording_path_outside_the_recordings_folder_is_not_served(recorded, tmp_path):
    svc, row, folder = recorded
    outside = tmp_path / "elsewhere" / "copy.mcap"
    outside.parent.mkdir()
    shutil.copyfile(row["recording"], outside)                # a real recording, but not where recordings live
    link = Path(row["recording"]).parent / "link.mcap"
    link.symlink_to(outside)                                  # inside the folder, resolving outside it
    with serve(svc) as c:
        ok = c.get(f"/api/v1/events/{row['id']}/frames").json()
        assert ok["available"] is True and ok["items"], ok
        assert c.get(f"/api/v1/events/{row['id']}/frames/0").status_code == 200
        for path in (outside, link, Path(row["recording"]).parent / ".." / "elsewhere" / "copy.mcap"):
            _point(folder / "ev.sqlite", row["id"], path)
            body = c.get(f"/api/v1/events/{row['id']}/frames").json()
            assert body["available"] is False and body["items"] == [], (path, body)
            assert c.get(f"/api/v1/events/{row['id']}/frames/0").status_code == 404


def test_export_refuses_recordings_outside_the_folder_and_symlinks_in_the_output(recorded, tmp_path, capsys):
    svc, row, folder = recorded
    db = str(folder / "ev.sqlite")
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("must stay as it is")
    name = f"event-{row['id']}-{Path(row['recording']).name}"
    (out / name).symlink_to(victim)
    assert _cli("events", "export", "--format", "mcap", "--id", str(row["id"]), "--db", db, "-o", str(out)) == 1
    err = capsys.readouterr().err
    assert "is a symlink: refused" in err and victim.read_text() == "must stay as it is", err
    (out / name).unlink()
    assert _cli("events", "export", "--format", "mcap", "--id", str(row["id"]), "--db", db, "-o", str(out)) == 0
    assert (out / name).read_bytes() == Path(row["recording"]).read_bytes() and _mode(out / name) == 0o600
    csv_link = tmp_path / "events.csv"
    csv_link.symlink_to(victim)
    assert _cli("events", "export", "--format", "csv", "--db", db, "-o", str(csv_link)) == 1
    assert "a symlink: refused" in capsys.readouterr().err and victim.read_text() == "must stay as it is"
    outside = tmp_path / "secret.mcap"
    shutil.copyfile(row["recording"], outside)
    _point(folder / "ev.sqlite", row["id"], outside)
    (out / name).unlink()
    assert _cli("events", "export", "--format", "mcap", "--id", str(row["id"]), "--db", db, "-o", str(out)) == 1
    err = capsys.readouterr().err
    assert "not under the recordings folder" in err and not (out / name).exists(), err
    assert _cli("events", "plot", str(row["id"]), "--db", db, "-o", str(tmp_path / "p.png")) == 0
    assert "not under the recordings folder" in capsys.readouterr().err   # drawn from the snapshot instead
