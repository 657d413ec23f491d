"""Recordings in an object store through one client (obstore): ``s3://bucket/prefix`` or ``file:///dir``.

S3 credentials, region and endpoint come from the usual ``AWS_*`` environment variables (``AWS_ENDPOINT_URL``
for MinIO, Ceph or moto; ``AWS_ALLOW_HTTP=true`` for a plain-HTTP endpoint). The client never retries on its
own: the shipper owns retries and backoff, so a store that is down costs one short timeout per attempt.
"""
from __future__ import annotations

from datetime import timedelta
from pathlib import Path
from urllib.parse import urlsplit

import obstore
from obstore.store import LocalStore, from_url

from fleet.names import redact

_RETRY = {"max_retries": 0, "retry_timeout": timedelta(seconds=5)}


class StoreError(RuntimeError):
    """The object store cannot be reached or refused the request; the text names the URL."""


def open_store(url: str):
    """The store at ``url``; ValueError for a scheme other than s3:// or file://."""
    parts = urlsplit(url)
    if parts.scheme == "file":
        if not parts.path.startswith("/"):
            raise ValueError(f"recordings URL {url!r}: file:// needs an absolute path (file:///dir)")
        return LocalStore(Path(parts.path), mkdir=True)
    if parts.scheme == "s3":
        if not parts.netloc:
            raise ValueError(f"recordings URL {redact(url)!r}: s3:// needs a bucket (s3://bucket/prefix)")
        return from_url(url, retry_config=_RETRY)  # object_store's own connect timeout: 5 s
    raise ValueError(f"recordings URL {redact(url)!r}: must be s3://bucket[/prefix] or file:///dir")


def put(store, key: str, data: bytes) -> None:
    """Write ``key`` whole (an S3 PUT and a local rename are both atomic: a reader never sees half)."""
    obstore.put(store, key, data)


def size(store, key: str):
    """The stored object's size in bytes, or None when there is none."""
    try:
        return int(obstore.head(store, key)["size"])
    except FileNotFoundError:
        return None


def get(store, key: str) -> bytes:
    return bytes(obstore.get(store, key).bytes())


def probe(store, url: str) -> None:
    """Reach the store once (a HEAD of a key that need not exist): StoreError naming the URL otherwise."""
    try:
        size(store, ".deepspatial-probe")
    except Exception as err:  # obstore raises its own exception types per backend
        raise StoreError(f"recordings store {redact(url)} unreachable: {_first_line(err)}") from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}"
