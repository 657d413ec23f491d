"""Model path resolution order, `deepspatial model fetch` against a real local HTTP server, and
`deepspatial detect` end to end on a tiny real ONNX model. Never touches the internet."""
import functools
import hashlib
import http.server
import json
import threading

import imageio.v3 as iio
import numpy as np
import pytest

from tests.support.onnx_fixtures import constant_output_model, yolox_cells, yolox_row
from perception.detector import DetectorError
from deepspatial import cli
from deepspatial import model_store as ms
from perception.detector import DetectorParams


@pytest.fixture
def env(tmp_path):
    """A private environment: the cache under tmp_path, no DEEPSPATIAL_MODEL."""
    return {"XDG_CACHE_HOME": str(tmp_path / "cache"), "HOME": str(tmp_path / "home")}


def touch(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x")
    return path


def test_cache_path_follows_xdg(env, tmp_path):
    assert ms.default_cache_path(env) == tmp_path / "cache" / "deepspatial" / "yolox_nano.onnx"
    assert ms.default_cache_path({"HOME": str(tmp_path)}) == tmp_path / ".cache" / "deepspatial" / "yolox_nano.onnx"
    assert ms.default_cache_path({"HOME": str(tmp_path), "XDG_CACHE_HOME": "relative/dir"}).is_relative_to(tmp_path)


def test_resolution_order_config_then_env_then_cache(env, tmp_path):
    cfg_model, env_model = touch(tmp_path / "cfg.onnx"), touch(tmp_path / "env.onnx")
    cache_model = touch(ms.default_cache_path(env))
    env[ms.ENV_VAR] = str(env_model)
    assert ms.resolve_model_path(str(cfg_model), env) == cfg_model
    assert ms.resolve_model_path(None, env) == env_model
    assert ms.resolve_model_path(str(tmp_path / "gone.onnx"), env) == env_model  # set but missing: next
    del env[ms.ENV_VAR]
    assert ms.resolve_model_path(None, env) == cache_model
    env[ms.ENV_VAR] = str(tmp_path / "gone-too.onnx")
    assert ms.resolve_model_path(None, env) == cache_model


def test_no_model_anywhere_names_every_path_and_the_fetch_command(env, tmp_path):
    env[ms.ENV_VAR] = str(tmp_path / "env.onnx")
    with pytest.raises(ms.ModelNotFoundError) as err:
        ms.resolve_model_path(str(tmp_path / "cfg.onnx"), env)
    msg = str(err.value)
    for p in (tmp_path / "cfg.onnx", tmp_path / "env.onnx", ms.default_cache_path(env)):
        assert str(p) in msg
    assert "deepspatial model fetch" in msg


def test_corrupt_cached_model_fails_at_open_naming_paths_and_fetch(env):
    cached = ms.default_cache_path(env)
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(DetectorError) as err:
        ms.open_detector(DetectorParams(), env)
    msg = str(err.value)
    assert str(cached) in msg and "deepspatial model fetch" in msg and "DEEPSPATIAL_MODEL" in msg


class _Server:
    """A real HTTP server on 127.0.0.1 serving one directory, counting the requests it answered."""

    def __init__(self, root):
        self.requests = 0
        outer = self

        class Handler(http.server.SimpleHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                outer.requests += 1
                super().do_GET()

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(root)))
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def url(self, name):
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/{name}"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def served(tmp_path):
    root = tmp_path / "www"
    root.mkdir()
    payload = constant_output_model(root / "model.onnx", np.zeros((1, 84, 85))).read_bytes()
    server = _Server(root)
    yield server, payload, hashlib.sha256(payload).hexdigest()
    server.close()


def test_fetch_downloads_verifies_and_skips_a_good_copy(served, env):
    server, payload, sha = served
    dest = ms.fetch_model(url=server.url("model.onnx"), sha256=sha, env=env)
    assert dest == ms.default_cache_path(env) and dest.read_bytes() == payload
    assert server.requests == 1
    ms.fetch_model(url=server.url("model.onnx"), sha256=sha, env=env)
    assert server.requests == 1  # already there with the right digest: no download
    ms.fetch_model(url=server.url("model.onnx"), sha256=sha, env=env, force=True)
    assert server.requests == 2
    assert sorted(p.name for p in dest.parent.iterdir()) == ["yolox_nano.onnx"]  # no temporary left


def test_fetch_refuses_a_sha_mismatch_and_writes_nothing(served, env):
    server, _, _ = served
    with pytest.raises(ms.FetchError, match="does not match") as err:
        ms.fetch_model(url=server.url("model.onnx"), env=env)  # the default model's digest
    assert ms.DEFAULT_MODEL_SHA256 in str(err.value)
    dest = ms.default_cache_path(env)
    assert not dest.exists() and list(dest.parent.iterdir()) == []


def test_fetch_mismatch_keeps_an_existing_file(served, env):
    server, _, _ = served
    dest = touch(ms.default_cache_path(env))
    with pytest.raises(ms.FetchError):
        ms.fetch_model(url=server.url("model.onnx"), env=env, force=True)
    assert dest.read_bytes() == b"x"


def test_fetch_http_error_is_clear(served, env):
    server, _, sha = served
    with pytest.raises(ms.FetchError, match="404"):
        ms.fetch_model(url=server.url("absent.onnx"), sha256=sha, env=env)
    with pytest.raises(ms.FetchError, match="64 hex digits"):
        ms.fetch_model(url=server.url("model.onnx"), sha256="abc", env=env)
    with pytest.raises(ms.FetchError, match="only http"):
        ms.fetch_model(url="ftp://127.0.0.1/model.onnx", sha256=sha, env=env)


def test_cli_model_fetch_then_path(served, env, monkeypatch, capsys):
    server, payload, sha = served
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv(ms.ENV_VAR, raising=False)
    assert cli.main(["model", "path"]) == 1
    assert "deepspatial model fetch" in capsys.readouterr().err
    assert cli.main(["model", "fetch", "--url", server.url("model.onnx")]) == 1  # default digest: refused
    assert "does not match" in capsys.readouterr().err
    assert cli.main(["model", "fetch", "--url", server.url("model.onnx"), "--sha256", sha]) == 0
    dest = ms.default_cache_path(env)
    assert capsys.readouterr().out.strip() == str(dest) and dest.read_bytes() == payload
    assert cli.main(["model", "path"]) == 0
    assert capsys.readouterr().out.strip() == str(dest)


def test_cli_detect_prints_json_lines_and_saves_annotated_copies(tmp_path, monkeypatch, capsys):
    cells = yolox_cells((256, 320))  # the default input: 320 wide, aspect 0.75
    out = np.zeros((1, len(cells), 85))
    idx, row = yolox_row(cells, 16, (100.0, 60.0, 64.0, 96.0), 0.9, {0: 0.9}, 80)
    out[0, idx] = row
    model = constant_output_model(tmp_path / "one_person.onnx", out, input_hw=(256, 320))
    img = tmp_path / "frame.png"
    iio.imwrite(img, np.full((480, 640, 3), 80, np.uint8))
    (tmp_path / "not_an_image.png").write_bytes(b"nope")
    monkeypatch.delenv(ms.ENV_VAR, raising=False)
    rc = cli.main(["detect", str(img), str(tmp_path / "not_an_image.png"), "--model", str(model),
                   "--save", str(tmp_path / "out")])
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert rc == 1 and len(lines) == 2
    r = 320 / 640
    assert lines[0]["classes"] == ["person"] and lines[0]["scores"] == [0.81]
    np.testing.assert_allclose(lines[0]["boxes"][0], [68 / r, 12 / r, 132 / r, 108 / r], atol=0.01)
    saved = iio.imread(lines[0]["saved"])
    assert saved.shape == (480, 640, 3) and tuple(saved[int(12 / r) + 1, 150]) != (80, 80, 80)
    assert "error" in lines[1] and lines[1]["file"].endswith("not_an_image.png")


def test_cli_detect_with_a_missing_model_fails_cleanly(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(ms.ENV_VAR, raising=False)
    assert cli.main(["detect", "whatever.png"]) == 2
    assert "deepspatial model fetch" in capsys.readouterr().err
