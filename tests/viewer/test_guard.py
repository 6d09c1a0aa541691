"""The viewer belongs to its user: a websocket from another site's page is refused (with a log
line saying why), a viewer on any host but loopback needs the token printed at start, and
recorded paths are new files inside --record-dir, never replacing one."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "cli"))

from lfplay.viewer.guard import Guard, is_loopback  # noqa: E402


class Req:
    def __init__(self, path="/", **headers):
        self.path = path
        self.headers = {k.replace("_", "-"): v for k, v in headers.items()}


def upgrade(origin=None, host="127.0.0.1:8080", path="/", **kw):
    h = dict(Upgrade="websocket", Host=host, **kw)
    if origin is not None:
        h["Origin"] = origin
    return Req(path, **h)


def test_websocket_origin_must_be_the_viewers_own():
    g = Guard("127.0.0.1", 8080, None)
    for ok in ("http://127.0.0.1:8080", "http://localhost:8080", "http://[::1]:8080"):
        assert g.check(upgrade(ok)) is None, ok
    for bad in ("http://evil.example", "http://localhost:8081", "https://127.0.0.1:8080", "null", None,
                "http://127.0.0.1:8080.evil.example"):
        why = g.check(upgrade(bad))
        assert why is not None and "Origin" in why and repr(bad) in why, bad
    assert g.check(Req("/", Host="127.0.0.1:8080")) is None  # the page itself (no upgrade, no token needed)
    # another host: its own address only (no loopback aliases)
    g = Guard("192.168.1.5", 9000, None)
    assert g.check(upgrade("http://192.168.1.5:9000", host="192.168.1.5:9000")) is None
    assert g.check(upgrade("http://localhost:9000", host="192.168.1.5:9000")) is not None


def test_a_token_is_needed_for_every_request_when_there_is_one():
    g = Guard("0.0.0.0", 8080, "s3cret")
    assert "token" in g.check(Req("/", Host="10.0.0.2:8080"))
    assert "token" in g.check(Req("/?token=wrong", Host="10.0.0.2:8080"))
    assert g.check(Req("/?token=s3cret", Host="10.0.0.2:8080")) is None
    assert g.check(Req("/index.js", Host="10.0.0.2:8080", Cookie="a=b; lfplay_view_token=s3cret")) is None
    ws = upgrade("http://10.0.0.2:8080", host="10.0.0.2:8080", Cookie="lfplay_view_token=s3cret")
    assert g.check(ws) is None
    assert g.check(upgrade("http://evil.example", host="10.0.0.2:8080", Cookie="lfplay_view_token=s3cret"))
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")


def test_view_binds_loopback_by_default_and_warns_elsewhere(monkeypatch, capsys, tmp_path):
    import lfplay.viewer.command as command
    from lfplay.cli.app import build_parser

    a = build_parser().parse_args(["view", "x.lf"])
    assert a.host == "127.0.0.1" and a.no_token is False
    started = {}

    class FakeViewer:
        def __init__(self, player, host, port, size, record_dir, token, stats=None):
            started.update(host=host, token=token)
            self.url = f"http://{host}:{port}/?token={token}"

        def stop(self):
            pass

    class FakePlayer:
        def close(self):
            pass

    import lfplay.playback.player as player_mod
    import lfplay.viewer.app as app

    monkeypatch.setattr(app, "Viewer", FakeViewer)
    monkeypatch.setattr(app, "check_port", lambda h, p: None)
    monkeypatch.setattr(player_mod, "open", lambda *a, **k: FakePlayer())
    monkeypatch.setattr(command.time, "sleep", lambda s: (_ for _ in ()).throw(KeyboardInterrupt))
    pytest.importorskip("viser")
    from lfplay.cli.app import main

    assert main(["view", "x.lf", "--render", "server", "--host", "0.0.0.0", "--record-dir", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert "warning" in err and "0.0.0.0" in err and started["token"] and started["token"] in out
    assert main(["view", "x.lf", "--render", "server", "--host", "0.0.0.0", "--no-token", "--record-dir", str(tmp_path)]) == 0
    assert started["token"] is None and "warning" in capsys.readouterr().err
    assert main(["view", "x.lf", "--render", "server", "--record-dir", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert started == {"host": "127.0.0.1", "token": None} and "warning" not in err
    assert main(["view", "x.lf", "--render", "server", "--record-dir", str(tmp_path / "missing")]) == 2
    assert "--record-dir" in capsys.readouterr().err


def test_recordings_are_new_files_inside_the_record_dir(tmp_path):
    from lfplay.geometry.pose import Pose
    from lfplay.viewer.convert import PathRecorder

    rec = PathRecorder()
    rec.add(0.0, Pose.look_at((0, 0, 2), (0, 0, 0), (0, 1, 0)))
    (tmp_path / "lfplay-path-1.json").write_text("mine")
    (tmp_path / "lfplay-path-1-2.json").symlink_to(tmp_path / "elsewhere.json")
    p = rec.save_new(tmp_path, "lfplay-path-1.json")
    assert p == tmp_path / "lfplay-path-1-3.json" and json.loads(p.read_text())["keyframes"]
    assert (tmp_path / "lfplay-path-1.json").read_text() == "mine" and not (tmp_path / "elsewhere.json").exists()
    from lfplay import Error

    for bad in ("../x.json", "a/b.json", ".."):
        with pytest.raises(Error, match="file name"):
            rec.save_new(tmp_path, bad)
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".")]


def test_a_live_viewer_refuses_a_foreign_origin(tmp_path, caplog):
    pytest.importorskip("viser")
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    import lfplay
    from lfplay.viewer.app import Viewer
    from test_safety import write_asset

    player = lfplay.open(write_asset(tmp_path / "a.lf"))
    viewer = Viewer(player, port=0, size=(8, 8), record_dir=tmp_path)
    try:
        url = f"ws://127.0.0.1:{viewer.port}/"
        with pytest.raises(InvalidStatus) as e:
            connect(url, origin="http://evil.example", subprotocols=["viser-v1"], open_timeout=10).close()
        assert e.value.response.status_code == 403
        assert any("evil.example" in why for why in viewer.guard.refused)
        assert any("evil.example" in r.getMessage() for r in caplog.records)
        try:  # its own Origin: the handshake goes through (whatever viser says afterwards)
            connect(url, origin=f"http://127.0.0.1:{viewer.port}", subprotocols=["viser-v1"], open_timeout=10).close()
        except InvalidStatus as e2:
            assert e2.response.status_code != 403
    finally:
        viewer.stop()
        player.close()
