"""The ``lfplay view`` command, registered by ``lfplay.cli.app.build_parser`` in two lines.

Two renderers behind one command: ``--render webgl`` (the default) serves the WebGL2 page of
``lfplay.viewer.webgl``, which draws the light field on the browser's own GPU (and shows
server-rendered frames where the browser lacks WebGL2 or the extensions it needs);
``--render server`` serves the viser viewer of ``lfplay.viewer.app``, every frame rendered here.
Both bind ``--host``/``--port`` alike and, off loopback, require the token printed at start
unless ``--no-token``.

It imports nothing from ``lfplay.cli`` (no import cycle): the CLI hands over its size
parser and the exception for an unavailable command.
"""

from __future__ import annotations

import time


RENDERERS = ("webgl", "server")
MAX_PIXELS_HELP = ("the most pixels --size may ask for (default: $LFPLAY_MAX_OUTPUT_PIXELS, else 16,777,216)")


def add_view_command(add, parse_size, unavailable: type[Exception]) -> None:
    """Add ``view`` with ``add(name, help, fn)``, the CLI's own sub-command registrar."""

    def cmd_view(a) -> int:
        return run(a, parse_size, unavailable)

    sp = add("view", "serve an interactive web viewer of an asset (needs the 'viewer' extra)", cmd_view)
    sp.add_argument("asset", help="asset folder")
    sp.add_argument("--render", choices=RENDERERS, default="webgl",
                    help="webgl: the browser draws the light field on its own GPU (WebGL2; frames from this "
                         "process where the browser lacks it); server: every frame rendered here (viser viewer, "
                         "needs the 'viewer' extra)")
    sp.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface; any "
                    "address but loopback needs the token printed at start, see --no-token)")
    sp.add_argument("--no-token", action="store_true",
                    help="serve another host than loopback without a token: anyone who can reach it may use it")
    sp.add_argument("--port", type=int, default=8080, help="port to listen on (0: any free port)")
    sp.add_argument("--size", default="512x512",
                    help="full-size render WxH (webgl: the page's canvas size); the server render takes the "
                         "browser window's aspect inside it")
    sp.add_argument("--device", default="cpu",
                    help="where the kernels run: cpu, cuda, cuda:N, or auto (a GPU where Warp finds one, else cpu)")
    sp.add_argument("--record-dir", default=".", help="existing folder for the camera paths that 'Record path' "
                    "saves (new files only, named by the viewer)")
    sp.add_argument("--max-pixels", type=int, default=None, help=MAX_PIXELS_HELP)
    sp.add_argument("--stats", default=None, metavar="FILE",
                    help="append one JSON line per image sent to a browser (--render server): t_pose, t_sent "
                         "(time.time() seconds: the camera pose received, the image sent), width, height, kind "
                         "(preview or refine), final, render_ms, client")


def run(a, parse_size, unavailable: type[Exception]) -> int:
    from lfplay.device import resolve as resolve_device
    from lfplay.playback.player import open as open_player
    import sys

    import lfplay.validate as V
    from lfplay.viewer.app import Viewer, check_port, record_folder
    from lfplay.viewer.guard import is_loopback, new_token

    size = parse_size(a.size, None if a.max_pixels is None else V.integer(a.max_pixels, "--max-pixels", lo=1))
    record_folder(a.record_dir)  # an existing folder, before anything starts
    token = None
    if not is_loopback(a.host):
        print(f"lfplay view: warning: serving on {a.host}, not loopback: anyone who can reach this address and "
              + ("port can use the viewer (--no-token)" if a.no_token else "port and has the token can use the viewer"),
              file=sys.stderr, flush=True)
        token = None if a.no_token else new_token()
    device = resolve_device(a.device, "--device")  # an unknown or missing device: exit 2 before anything starts
    check_port(a.host, a.port)  # before the asset loads: a port in use is the quicker message
    stats = getattr(a, "stats", None)
    if stats is not None:
        from lfplay.errors import Error
        from lfplay.viewer.app import check_stats_path

        if getattr(a, "render", "server") != "server":
            raise Error(f"--stats {stats}: records the images this process renders; it needs --render server")
        check_stats_path(stats)
    if getattr(a, "render", "webgl") == "webgl":
        return _run_webgl(a, size, token, device)
    player = open_player(a.asset, device=device)  # a frame that fails while viewing: a message in the page, the last good frame held
    try:
        import viser  # noqa: F401  (the optional extra, not an lfplay module)
    except ModuleNotFoundError as e:
        player.close()
        if (e.name or "").split(".")[0] != "viser":
            raise  # a package viser needs is broken: the bug it is
        raise unavailable("command 'view' needs the optional package 'viser', which is not installed; install it "
                          "with: pip install 'lfplay[viewer]'") from None
    viewer = Viewer(player, a.host, a.port, size, record_dir=a.record_dir, token=token, stats=stats)
    print(f"lfplay view: {a.asset} at {viewer.url} (Ctrl-C to stop)", flush=True)
    return _until_interrupted(viewer.stop, player.close)


def _run_webgl(a, size, token, device) -> int:
    """``--render webgl``: the WebGL2 page (``lfplay.viewer.webgl.serve``) until Ctrl-C."""
    from lfplay.viewer.webgl import serve

    server = serve(a.asset, a.host, a.port, token=token, device=device, no_token=bool(a.no_token))
    url = server.url + ("&" if "?" in server.url else "?") + f"view={size[0]}x{size[1]}"
    print(f"lfplay view: {a.asset} at {url} (WebGL2 in the browser; Ctrl-C to stop)", flush=True)
    return _until_interrupted(server.close)


def _until_interrupted(*close) -> int:
    """Serve until Ctrl-C, then call each of ``close`` in turn; exit code 0."""
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        for fn in close:
            fn()
    return 0
