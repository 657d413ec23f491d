"""Real servers for the fleet tests: a PostgreSQL cluster from Debian's binaries in a temporary directory (as the
``postgres`` user when we are root), and moto's S3-compatible server on 127.0.0.1. Both are waited for on a
condition (pg_ctl -w, an HTTP answer), never a sleep."""
from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

import pytest

SHIP_PASSWORD = "ship-secret"
REVIEW_PASSWORD = "review-secret"
ADMIN_PASSWORD = "admin-secret"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pg_bin() -> Optional[Path]:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


class PgCluster:
    """One throw-away cluster: an admin, the shipper's role (owns database ``fleet``) and a read-only reviewer."""

    def __init__(self, settings: Optional[dict] = None) -> None:
        self.bin = pg_bin()
        if self.bin is None:
            pytest.skip("PostgreSQL server binaries missing (make postgres installs them)")
        self.root = Path(tempfile.mkdtemp(prefix="deepspatial-pg-"))
        self.data = self.root / "data"
        self.port = free_port()
        self.settings = {"fsync": "off", "synchronous_commit": "off", "full_page_writes": "off",
                         "max_connections": "200", **(settings or {})}
        self._as_user = []
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres")
            self._as_user = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args: str, timeout: float = 60.0) -> None:
        subprocess.run(self._as_user + list(args), check=True, timeout=timeout, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE)

    def init(self) -> "PgCluster":
        pw = self.root / "pw"
        pw.write_text(ADMIN_PASSWORD)
        if self._as_user:
            shutil.chown(pw, "postgres")
        self._run(str(self.bin / "initdb"), "-D", str(self.data), "-U", "admin", "--pwfile", str(pw),
                  "--auth-local=trust", "--auth-host=scram-sha-256", "-E", "UTF8", "--no-sync")
        with open(self.data / "postgresql.conf", "a") as conf:
            conf.write(f"\nport = {self.port}\nlisten_addresses = '127.0.0.1'\n"
                       f"unix_socket_directories = '{self.root}'\n")
            for k, v in self.settings.items():
                conf.write(f"{k} = {v}\n")
        self.start()
        self.admin_sql(f"CREATE ROLE ds_ship LOGIN PASSWORD '{SHIP_PASSWORD}'",
                       f"CREATE ROLE ds_review LOGIN PASSWORD '{REVIEW_PASSWORD}'",
                       "GRANT pg_read_all_data TO ds_review",
                       "CREATE DATABASE fleet OWNER ds_ship")
        return self

    def start(self) -> None:
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-w", "-t", "60", "-l",
                  str(self.root / "log"), "start")

    def stop(self, mode: str = "fast") -> None:
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-w", "-t", "60", "-m", mode, "stop")

    def admin_sql(self, *statements: str, db: str = "postgres") -> None:
        import psycopg

        with psycopg.connect(self.url("admin", ADMIN_PASSWORD, db), autocommit=True) as conn:
            for s in statements:
                conn.execute(s)

    def url(self, user: str, password: str, db: str = "fleet") -> str:
        return f"postgresql://{user}:{password}@127.0.0.1:{self.port}/{db}"

    @property
    def ship_url(self) -> str:
        return self.url("ds_ship", SHIP_PASSWORD)

    @property
    def review_url(self) -> str:
        return self.url("ds_review", REVIEW_PASSWORD)

    def close(self) -> None:
        try:
            self.stop("immediate")
        except subprocess.CalledProcessError:
            pass
        shutil.rmtree(self.root, ignore_errors=True)


class S3Server:
    """moto's S3 server on 127.0.0.1, one bucket; ``env`` is what a client (obstore) needs to reach it."""

    def __init__(self, bucket: str = "recordings") -> None:
        exe = Path(sys.executable).parent / "moto_server"
        if not exe.exists():
            pytest.skip("moto_server missing (pip install 'moto[server]')")
        self.port = free_port()
        self.bucket = bucket
        self.proc = subprocess.Popen([str(exe), "-H", "127.0.0.1", "-p", str(self.port)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.endpoint = f"http://127.0.0.1:{self.port}"
        self.env = {"AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test", "AWS_REGION": "us-east-1",
                    "AWS_ENDPOINT_URL": self.endpoint, "AWS_ALLOW_HTTP": "true"}
        import boto3

        deadline = time.monotonic() + 30.0
        while True:
            try:
                boto3.client("s3", endpoint_url=self.endpoint, aws_access_key_id="test",
                             aws_secret_access_key="test", region_name="us-east-1").create_bucket(Bucket=bucket)
                break
            except Exception:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    self.close()
                    raise RuntimeError("moto_server did not answer within 30 s")
                time.sleep(0.1)

    @property
    def url(self) -> str:
        return f"s3://{self.bucket}/fleet"

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(10)
