"""The ``lfplay view`` command, registered by ``lfplay.cli.app.build_parser`` in two lines.

It imports nothing from ``lfplay.cli`` (no import cycle): the CLI hands over its size
parser and the exception for an unavailable command.
"""

from __future__ import annotations

import time


def add_view_command(add, parse_size, unavailable: type[Exception]) -> None:
    """Add ``view`` with ``add(name, help, fn)``, the CLI's own sub-command registrar."""

    def cmd_view(a) -> int:
        return run(a, parse_size, unavailable)

    sp = add("view", "serve an interactive web viewer of an asset (needs the 'viewer' extra)", cmd_view)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    sp.add_argument("--port", type=int, default=8080, help="port to listen on (0: any free port)")
    sp.add_argument("--size", default="512x512",
                    help="full-size render WxH; the render takes the browser window's aspect inside it")
    sp.add_argument("--device", default="cpu", choices=["cpu"],
                    help="where to render: only 'cpu' for now (lfplay.open runs the Warp kernels on the CPU)")
    sp.add_argument("--record-dir", default=".", help="folder for the camera paths that 'Record path' saves")


def run(a, parse_size, unavailable: type[Exception]) -> int:
    from lfplay.playback.player import open as open_player
    from lfplay.viewer.app import Viewer, check_port

    size = parse_size(a.size)
    check_port(a.host, a.port)  # before the asset loads: a port in use is the quicker message
    player = open_player(a.asset)  # a frame that fails while viewing: a message in the page, the last good frame held
    try:
        import viser  # noqa: F401  (the optional extra, not an lfplay module)
    except ImportError as e:
        player.close()
        raise unavailable(f"command 'view' needs viser: pip install -e '.[viewer]' ({e})") from None
    viewer = Viewer(player, a.host, a.port, size, record_dir=a.record_dir)
    print(f"lfplay view: {a.asset} at {viewer.url} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
        player.close()
    return 0
