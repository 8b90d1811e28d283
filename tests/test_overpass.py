"""The Overpass path against a real HTTP server on 127.0.0.1, started by the tests."""

import hashlib
import json
import socket
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from osm_xml import small_town

from activescout.errors import UserError
from activescout.maps import pipeline
from activescout.maps.bbox import check_bbox, parse_bbox
from activescout.maps.pipeline import fetch_bbox

BBOX = (39.999, -75.001, 40.001, -74.999)  # around small_town's origin (40, -75)


class FakeOverpass:
    """A real HTTP server answering every POST with a fixed status and body."""

    def __init__(self, status: int = 200, body: bytes = b"", delay_s: float = 0.0,
                 content_type: str = "application/osm3s+xml") -> None:
        self.status, self.body, self.delay_s = status, body, delay_s
        self.content_type = content_type
        self.queries: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 (http.server's naming)
                length = int(self.headers.get("Content-Length", 0))
                form = urllib.parse.parse_qs(self.rfile.read(length).decode())
                outer.queries.append(form.get("data", [""])[0])
                time.sleep(outer.delay_s)
                try:
                    self.send_response(outer.status)
                    self.send_header("Content-Type", outer.content_type)
                    self.send_header("Content-Length", str(len(outer.body)))
                    self.end_headers()
                    self.wfile.write(outer.body)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up waiting (the timeout test)

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/api/interpreter"
        # shutdown() returns at the serve loop's next poll: 0.5 s by default, in every test
        self.thread = threading.Thread(target=self.server.serve_forever,
                                       kwargs={"poll_interval": 0.02}, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def maps_root(tmp_path, monkeypatch):
    root = tmp_path / "maps"
    root.mkdir()
    monkeypatch.setenv("ACTIVESCOUT_MAPS_DIR", str(root))
    monkeypatch.delenv(pipeline.OVERPASS_ENV, raising=False)
    return root


def test_download_builds_the_map_and_keeps_the_raw_file(maps_root):
    body = small_town().text().encode()
    with FakeOverpass(body=body) as server:
        built = fetch_bbox(*BBOX, name="town", overpass_url=server.url)
    query = server.queries[0]
    assert "[out:xml]" in query and 'way["building"](39.999,-75.001,40.001,-74.999)' in query
    assert "(._;>;);" in query and "out body;" in query
    assert built.folder == maps_root / "town"
    assert (built.folder / "source.osm").read_bytes() == body
    meta = json.loads((built.folder / "meta.json").read_text())
    assert meta["buildings"] == 3
    assert meta["source_file"] == "source.osm"
    assert meta["source_sha256"] == hashlib.sha256(body).hexdigest()
    assert meta["overpass_url"] == server.url and meta["bbox_swne"] == list(BBOX)
    assert (meta["origin_lat"], meta["origin_lon"]) == pytest.approx((40.0, -75.0))


def test_endpoint_from_the_environment(maps_root, monkeypatch):
    with FakeOverpass(body=small_town().text().encode()) as server:
        monkeypatch.setenv(pipeline.OVERPASS_ENV, server.url)
        fetch_bbox(*BBOX, name="town")
    assert len(server.queries) == 1


@pytest.mark.parametrize("status, body, message", [
    (429, b"rate limited", "rate-limiting.*HTTP 429"),
    (500, b"<html><body>boom</body></html>", "HTTP 500"),
    (504, b"<html>busy</html>", "HTTP 504"),
    (400, b"<html><p><strong style=\"color:#FF0000\">Error</strong>: line 1: parse error: "
          b"Unknown type \"wey\"</p></html>", "HTTP 400.*parse error"),
    (200, b'<?xml version="1.0"?><osm version="0.6"><remark> runtime error: Query timed out '
          b'in "query" at line 3 after 181 seconds. </remark></osm>', "runtime error: Query timed"),
    (200, b"<!DOCTYPE html><html><body>maintenance</body></html>", "HTML page"),
    (200, b'<?xml version="1.0"?><osm version="0.6"></osm>', "no buildings in the box"),
])
def test_server_errors_raise_one_line_and_leave_no_folder(maps_root, status, body, message):
    with FakeOverpass(status=status, body=body) as server, \
            pytest.raises(UserError, match=message) as info:
        fetch_bbox(*BBOX, name="town", overpass_url=server.url)
    assert "\n" not in str(info.value)
    assert list(maps_root.iterdir()) == []


def test_closed_port_is_unreachable(maps_root):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(UserError, match="cannot reach the Overpass server.*connection refused"):
        fetch_bbox(*BBOX, name="town", overpass_url=f"http://127.0.0.1:{port}/api/interpreter")
    assert list(maps_root.iterdir()) == []


def test_slow_server_times_out(maps_root, monkeypatch):
    monkeypatch.setattr(pipeline, "CLIENT_GRACE_S", 0.0)
    with FakeOverpass(body=small_town().text().encode(), delay_s=3.0) as server, \
            pytest.raises(UserError, match="did not answer within 1 s"):
        fetch_bbox(*BBOX, name="town", overpass_url=server.url, timeout_s=1.0)
    assert list(maps_root.iterdir()) == []


def test_existing_name_fails_before_downloading(maps_root):
    (maps_root / "town").mkdir()
    with FakeOverpass(body=small_town().text().encode()) as server, \
            pytest.raises(UserError, match="already exists.*--force"):
        fetch_bbox(*BBOX, name="town", overpass_url=server.url)
    assert server.queries == []


@pytest.mark.parametrize("text, message", [
    ("1,2,3", "not four numbers"), ("a,b,c,d", "not four numbers"),
    ("40.1,-75,40.0,-74.9", "inverted"), ("40,-74.9,40.1,-75", "inverted"),
    ("95,-75,96,-74", "latitudes must be"),
    ("39.9,-75.3,40.1,-75.0", "more than the limit of 25 km"),
])
def test_bad_bbox(text, message):
    with pytest.raises(UserError, match=message):
        check_bbox(*parse_bbox(text))


def test_area_limit_can_be_raised():
    assert 25 < check_bbox(39.9, -75.3, 40.1, -75.0, max_area_km2=1000) < 1000
    assert check_bbox(*BBOX) == pytest.approx(0.222 * 0.171, rel=0.02)  # km x km
